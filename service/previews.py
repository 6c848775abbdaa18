"""Previews: the image so far, built tile by tile from Redis, and a small in-memory cache of their
PNGs keyed by job and its count of committed tiles.

A preview is at most imaging.PREVIEW_MAX pixels on its long side, so what one build holds is
bounded whatever the job's size: the small image's sums (imaging.Downscaler) and one batch of
tile pixels from Redis (READ_BYTES, one HMGET); BUILDS previews are built at once at most."""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Iterator

import numpy as np

from tracer.tiles import tile_grid
from worker.pixels import decode_spp
from worker.queue import Queue

from .imaging import Downscaler, preview_png, preview_scale

MiB = 1024 * 1024
READ_BYTES = 8 * MiB  # tile pixels read from Redis at a time (at least one tile)
BUILDS = 2  # previews built at the same time, at most (the others wait)


def tile_batches(queue: Queue, job: str, tiles_total: int, tile_size: int) -> Iterator:
    """(tile index, its pixels or None) for every tile of the job, read READ_BYTES at a time."""
    per = max(1, READ_BYTES // (12 * tile_size * tile_size))
    for start in range(0, tiles_total, per):
        tiles = list(range(start, min(tiles_total, start + per)))
        yield from zip(tiles, queue.some_tile_pixels(job, tiles), strict=True)


def build_samples_map(queue: Queue, rec: dict) -> bytes:
    """A progressive job's convergence map: each pixel's samples so far over the most any pixel
    may take (white: max_spp), grey PNG at the preview's size; the checkerboard where no pass has
    been."""
    width, height, size = rec["width"], rec["height"], rec["tile_size"]
    shrink = Downscaler(width, height, preview_scale(width, height))
    rects = tile_grid(width, height, size)
    per = max(1, READ_BYTES // (4 * size * size))
    top = max(1, rec.get("max_spp") or rec["spp"])
    for start in range(0, len(rects), per):
        tiles = list(range(start, min(len(rects), start + per)))
        for t, data in zip(tiles, queue.some_tile_spp(rec["id"], tiles), strict=True):
            if data is not None:
                spp = decode_spp(data, rects[t]).astype(np.float32) / top
                shrink.add(rects[t], np.repeat(spp[:, :, None], 3, axis=2))
    return shrink.png()


def build_preview(queue: Queue, rec: dict) -> bytes:
    """The preview PNG of a job (its record `rec`) from its committed tiles."""
    tiles = tile_batches(queue, rec["id"], rec["tiles_total"], rec["tile_size"])
    return preview_png(rec["width"], rec["height"], rec["tile_size"], tiles)


class PreviewCache:
    """The newest preview per job, valid while the job's tiles_done is unchanged (LRU, at most
    `capacity` previews and `max_bytes` of them)."""

    def __init__(self, capacity: int = 32, max_bytes: int = 64 * MiB) -> None:
        self.capacity = capacity
        self.max_bytes = max_bytes
        self._items: OrderedDict[str, tuple[object, bytes]] = OrderedDict()
        self._lock = threading.Lock()
        self._builds = threading.BoundedSemaphore(BUILDS)

    def get(self, job: str, tiles_done: object) -> bytes | None:
        with self._lock:
            item = self._items.get(job)
            if item is None or item[0] != tiles_done:
                return None
            self._items.move_to_end(job)
            return item[1]

    def put(self, job: str, tiles_done: object, png: bytes) -> None:
        with self._lock:
            self._items[job] = (tiles_done, png)
            self._items.move_to_end(job)
            size = sum(len(p) for _, p in self._items.values())
            while len(self._items) > self.capacity or (size > self.max_bytes and self._items):
                size -= len(self._items.popitem(last=False)[1][1])

    def drop(self, job: str) -> None:
        with self._lock:
            self._items.pop(job, None)

    def get_or_build(self, queue: Queue, rec: dict) -> bytes:
        """The cached preview of the job as of `rec`, else one built now (BUILDS at a time; a
        request that waited for another's build of the same preview takes it from the cache)."""
        job, done = rec["id"], (rec.get("pass", 1), rec["tiles_done"])  # a new pass: a new image
        png = self.get(job, done)
        if png is None:
            with self._builds:
                png = self.get(job, done)
                if png is None:
                    png = build_preview(queue, rec)
                    self.put(job, done, png)
        return png
