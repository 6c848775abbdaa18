"""Built scenes, per worker process: each job's World (its Embree BVH) is built once, and shared
by the process's render threads (`rayfarm worker --procs N`): one World per scene per host.

The uploaded files a scene needs are written under the cache's own temp folder while it is
cached: an evicted scene's files go with it, and close() (the worker's exit) removes the folder,
so a worker never keeps more than `capacity` scenes' files on disk."""

from __future__ import annotations

import hashlib
import logging
import os
import re
import shutil
import tempfile
import threading
import time
from collections import OrderedDict
from pathlib import Path, PurePosixPath

from tracer.loading import load_scene
from tracer.photon_map import PhotonMap
from tracer.radiosity import RadiositySolution
from tracer.world import World

from .queue import Queue

log = logging.getLogger("rayfarm.worker")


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
    """Least-recently-used Worlds by scene hash (a few: each holds a BVH). Thread-safe: threads
    that ask for the same scene at once wait for one build."""

    def __init__(self, queue: Queue, capacity: int = 2, root: Path | None = None):
        self.queue = queue
        self.capacity = capacity
        self.root = Path(root or tempfile.mkdtemp(prefix="rayfarm-scenes-"))
        self._worlds: OrderedDict[str, World] = OrderedDict()
        self.builds = 0  # how many Worlds this process built (tests check it)
        self._lock = threading.Lock()  # the dict
        self._building: dict[str, threading.Lock] = {}  # one build of a scene at a time

    def get(self, scene_hash: str, job: str = "", prepass: str = "") -> World:
        """The scene's World; with `prepass` (a digest), built from job's prepass results
        (worker/schedule.py: the radiosity solution and photon map one worker computed for the
        job), never from a solve or a map of its own."""
        key = f"{scene_hash}:{prepass}" if prepass else scene_hash
        with self._lock:
            world = self._cached(key)
            if world is not None:
                return world
            building = self._building.setdefault(key, threading.Lock())
        with building:  # a second thread for the same scene waits here, then finds it built
            with self._lock:
                world = self._cached(key)
            if world is not None:
                return world
            start = time.perf_counter()
            world = self._build(scene_hash, self._prepass(job, prepass) if prepass else {})
            log.info("scene %s built in %.2f s", scene_hash[:12], time.perf_counter() - start)
            self._keep(key, world)
            return world

    def keep(self, scene_hash: str, prepass: str, world: World) -> None:
        """Cache `world` (the prepass's own, its solution computed here) under the digest of
        the results it stored: this worker renders the job's tiles without a second build."""
        self._keep(f"{scene_hash}:{prepass}", world)

    def _keep(self, key: str, world: World) -> None:
        with self._lock:
            self._building.pop(key, None)
            self.builds += 1
            self._worlds[key] = world
            while len(self._worlds) > self.capacity:
                old, _ = self._worlds.popitem(last=False)  # a thread may still render it
                if not any(k.split(":")[0] == old.split(":")[0] for k in self._worlds):
                    shutil.rmtree(self._folder(old.split(":")[0]), ignore_errors=True)

    def _prepass(self, job: str, digest: str) -> dict:
        """World's keyword arguments from the job's prepass results: its radiosity solution and
        its photon map, as the worker that computed them stored them."""
        data = self.queue.get_prepass(job)
        if data.get("digest", b"").decode() != digest:
            raise ValueError(f"job {job}'s prepass results are not the ones its tiles name")
        out: dict = {}
        if data.get("radiosity"):
            out["radiosity"] = RadiositySolution.from_bytes(data["radiosity"])
        if data.get("photons"):
            out["caustics"] = PhotonMap.from_bytes(data["photons"])
        return out

    def _cached(self, scene_hash: str) -> World | None:
        world = self._worlds.get(scene_hash)
        if world is not None:
            self._worlds.move_to_end(scene_hash)
        return world

    def _build(self, scene_hash: str, given: dict) -> World:
        """The scene's World; `given`: its prepass results (World's radiosity=, caustics=)."""
        doc, assets = self.queue.get_scene(scene_hash)
        folder = self._folder(scene_hash)
        folder.mkdir(parents=True, exist_ok=True)
        try:
            write_assets(folder, assets)
            world = World(load_scene(doc.encode(), base_dir=folder), **given)
        except BaseException:
            shutil.rmtree(folder, ignore_errors=True)
            raise
        return world

    def public(self, text: str) -> str:
        """`text` (an error message) without this cache's folders: a scene's files are named by
        their path in the upload, never by where this worker keeps them."""
        inside = re.compile(re.escape(f"{self.root}{os.sep}") + r"[0-9a-f]{16}" + re.escape(os.sep))
        return inside.sub("", text).replace(str(self.root), "<scenes>")

    def _folder(self, scene_hash: str) -> Path:
        return self.root / hashlib.sha256(scene_hash.encode()).hexdigest()[:16]

    def close(self) -> None:
        """Forget every scene and remove the cache's folder."""
        with self._lock:
            self._worlds.clear()
        shutil.rmtree(self.root, ignore_errors=True)
