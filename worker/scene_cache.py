"""Built scenes, per worker process: each job's World (its Embree BVH) is built once."""

from __future__ import annotations

import hashlib
import tempfile
from collections import OrderedDict
from pathlib import Path, PurePosixPath

from tracer.loading import load_scene
from tracer.world import World

from .queue import Queue


def write_assets(folder: Path, assets: dict[str, bytes]) -> None:
    """Write uploaded files under folder; paths were checked on upload, and again here."""
    for rel, data in assets.items():
        p = PurePosixPath(rel)
        if p.is_absolute() or ".." in p.parts:
            raise ValueError(f"asset path {rel!r} is not inside the scene folder")
        dest = folder.joinpath(*p.parts)
        dest.parent.mkdir(parents=True, exist_ok=True)
        dest.write_bytes(data)


class SceneCache:
    """Least-recently-used Worlds by scene hash (a few: each holds a BVH)."""

    def __init__(self, queue: Queue, capacity: int = 2, root: Path | None = None):
        self.queue = queue
        self.capacity = capacity
        self.root = Path(root or tempfile.mkdtemp(prefix="rayfarm-scenes-"))
        self._worlds: OrderedDict[str, World] = OrderedDict()
        self.builds = 0  # how many Worlds this process built (tests check it)

    def get(self, scene_hash: str) -> World:
        world = self._worlds.get(scene_hash)
        if world is not None:
            self._worlds.move_to_end(scene_hash)
            return world
        doc, assets = self.queue.get_scene(scene_hash)
        folder = self.root / hashlib.sha256(scene_hash.encode()).hexdigest()[:16]
        folder.mkdir(parents=True, exist_ok=True)
        write_assets(folder, assets)
        world = World(load_scene(doc.encode(), base_dir=folder))
        self.builds += 1
        self._worlds[scene_hash] = world
        while len(self._worlds) > self.capacity:
            self._worlds.popitem(last=False)
        return world
