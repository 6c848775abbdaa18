"""A small in-memory cache of preview PNGs, keyed by job and its count of committed tiles."""

from __future__ import annotations

import threading
from collections import OrderedDict


class PreviewCache:
    """The newest preview per job, valid while the job's tiles_done is unchanged (LRU)."""

    def __init__(self, capacity: int = 32) -> None:
        self.capacity = capacity
        self._items: OrderedDict[str, tuple[int, bytes]] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, job: str, tiles_done: int) -> bytes | None:
        with self._lock:
            item = self._items.get(job)
            if item is None or item[0] != tiles_done:
                return None
            self._items.move_to_end(job)
            return item[1]

    def put(self, job: str, tiles_done: int, png: bytes) -> None:
        with self._lock:
            self._items[job] = (tiles_done, png)
            self._items.move_to_end(job)
            while len(self._items) > self.capacity:
                self._items.popitem(last=False)

    def drop(self, job: str) -> None:
        with self._lock:
            self._items.pop(job, None)
