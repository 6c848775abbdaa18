"""Rendering on all cores of one machine: a process pool, one World per process.

Tiles are independent (the image never depends on tiling), so workers render whole tiles and the
parent pastes them in. Each worker process builds the scene's World once, at start-up.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from collections.abc import Callable, Iterator

import numpy as np

from .render import render_tile
from .scene import Scene
from .tiles import Rect, tile_grid
from .whitted import new_stats
from .world import World

_WORLD: World | None = None
_BUILD_SECONDS = 0.0  # the last World(scene) built in this process


def _init(scene: Scene) -> None:
    global _WORLD, _BUILD_SECONDS
    start = time.perf_counter()
    _WORLD = World(scene)
    _BUILD_SECONDS = time.perf_counter() - start


def _work(rect: Rect):
    stats = new_stats()
    start = time.perf_counter()
    pixels = render_tile(_WORLD, rect, stats)
    stats["seconds"] = time.perf_counter() - start
    stats.update(_WORLD.hits.counters.as_dict())
    _WORLD.hits.counters.__init__()  # counters are per tile from here on
    return rect, pixels, stats


def render_tiles(scene: Scene, tile_size: int = 64, workers: int | None = None) -> Iterator[tuple]:
    """Yield (rect, pixels, stats) for every tile, in completion order.

    Where the OS can fork, the World (and its Embree BVH, built with it) is built once here and
    the worker processes inherit it: no per-process import or build. Traversal (rtcIntersect1 /
    rtcOccluded1) needs none of Embree's build threads, so it is fork-safe once the BVH exists.
    Elsewhere each process of a spawn pool builds its own."""
    tiles = tile_grid(scene.image.width, scene.image.height, tile_size)
    workers = workers or os.cpu_count() or 1
    if workers == 1:
        _init(scene)
        yield from map(_work, tiles)
        return
    if "fork" in mp.get_all_start_methods():
        _init(scene)
        with mp.get_context("fork").Pool(workers) as pool:
            yield from pool.imap_unordered(_work, tiles, chunksize=1)
        return
    with mp.get_context("spawn").Pool(workers, initializer=_init, initargs=(scene,)) as pool:
        yield from pool.imap_unordered(_work, tiles, chunksize=1)


def render_parallel(
    scene: Scene,
    tile_size: int = 64,
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[np.ndarray, dict]:
    """The whole image (h, w, 3) float32 and the summed stats (with ``build_seconds``: the
    World's build in this process, 0 where each spawned worker builds its own)."""
    global _BUILD_SECONDS
    _BUILD_SECONDS = 0.0
    img = np.zeros((scene.image.height, scene.image.width, 3), dtype=np.float32)
    total: dict = {}
    n = len(tile_grid(scene.image.width, scene.image.height, tile_size))
    for k, (rect, pixels, stats) in enumerate(render_tiles(scene, tile_size, workers), 1):
        img[rect.y0 : rect.y1, rect.x0 : rect.x1] = pixels
        for key, val in stats.items():
            total[key] = total.get(key, 0) + val
        if progress:
            progress(k, n)
    total["build_seconds"] = _BUILD_SECONDS
    return img, total
