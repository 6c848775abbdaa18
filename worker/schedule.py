"""Scheduling by cost and progressive passes: the part of the farm's Redis protocol (a base of
worker.queue.Queue; the keys are worker/keys.py's, the scripts worker/lua/'s) that decides which
tile a worker gets next and when a progressive job's next pass starts.

- The cost probe: a job created with `probe` holds one task (tile PROBE) until a worker has
  estimated every tile's cost (tracer/cost.py); that worker queues the tiles most expensive
  first (longest processing time first: the job's tail is a short tile, not a long one) and
  stores the estimates (rf:job:{id}:cost), then ends the probe (probe.lua).
- Passes: each committed tile of a progressive job leaves its state and the predicted seconds
  of its next pass; when a pass's last tile is in, the assembler calls `start_next_pass`, which
  queues the tiles that still refine, most expensive first by those predictions.
- The prepass: a scene that needs per-job data (its radiosity solution) gets the probe's task
  whatever its size; that worker computes the data, stores it once (`put_prepass`, under its
  digest, which the job's tiles carry) and every worker builds its World from those bytes.
- The ETA (service/views.py) reads the job's cost_total and cost_done (the predicted costs of
  the pass's tiles, all and committed), pass_seconds and pass_next.
"""

from __future__ import annotations

import hashlib
import time

import numpy as np

from .keys import (
    K_ACTIVE,
    K_ASSEMBLE,
    K_EVENTS,
    k_cost,
    k_done,
    k_events,
    k_job,
    k_pixels,
    k_prepass,
    k_settled,
    k_spp,
    k_state,
    k_tiles,
)

QUEUE_BATCH = 5_000  # tiles queued per script call (one call never holds Redis for long)


def _s(x) -> str:
    return x.decode() if isinstance(x, bytes) else str(x)


def by_cost(costs: dict[int, float]) -> list[int]:
    """Tile indices, most expensive first; equal costs in index order (a stable schedule)."""
    tiles = np.fromiter(costs.keys(), np.int64, len(costs))
    values = np.fromiter(costs.values(), np.float64, len(costs))
    return tiles[np.lexsort((tiles, -values))].tolist()


class Schedule:
    """Needs `self.r` and `self._queue_tiles`, `self._next_pass`, `self._probe` (Queue's)."""

    def queue_in_order(self, job: str, rev: int, pass_no: int, tiles: list[int]) -> int:
        """Queue these tiles of a live job (at revision rev) for pass pass_no, in this order;
        0 once the job is no longer live at rev. Returns the number queued."""
        rec = self.r.hmget(k_job(job), ["scene", "width", "height", "tile_size"])
        if rec[0] is None:
            return 0
        scene, width, height, size = (_s(x) for x in rec)
        prog = int(_s(self.r.hget(k_job(job), "progressive") or "0") == "1")
        n = 0
        for a in range(0, len(tiles), QUEUE_BATCH):
            batch = ",".join(map(str, tiles[a : a + QUEUE_BATCH]))
            args = [job, rev, scene, width, height, size, pass_no, prog, 1, batch]
            n += int(self._queue_tiles(keys=[k_tiles(job), k_job(job), K_EVENTS], args=args))
        return n

    def put_prepass(self, job: str, data: dict[str, bytes], seconds: float) -> str:
        """The prepass's results (name → bytes), once per job: stored under their digest, which
        the job's tiles then carry (queue_tiles.lua), so every worker renders them with the same
        bytes. Returns the digest ("" for no results: only the prepass's seconds are kept)."""
        if not data:
            self.r.hset(k_job(job), "prepass_s", repr(float(seconds)))
            return ""
        h = hashlib.sha256()
        for name in sorted(data):
            h.update(name.encode() + b"\0" + hashlib.sha256(data[name]).digest())
        digest = h.hexdigest()[:32]
        p = self.r.pipeline(transaction=True)
        p.hset(k_prepass(job), mapping={**data, "digest": digest})
        p.hset(k_job(job), mapping={"prepass": digest, "prepass_s": repr(float(seconds))})
        p.execute()
        return digest

    def get_prepass(self, job: str) -> dict[str, bytes]:
        """The job's prepass results (empty when there are none, or the job is gone)."""
        return {_s(k): v for k, v in self.r.hgetall(k_prepass(job)).items()}

    def tile_size(self, tile) -> int:
        """The tile edge of the tile's job (the probe's task is the whole image)."""
        return int(self.r.hget(k_job(tile.job), "tile_size") or 0) or max(tile.x1, tile.y1)

    def end_probe(self, tile, consumer: str, costs: list[float]) -> bool:
        """The probe's worker: store the tiles' estimated costs, queue them most expensive
        first, end the probe. False (nothing queued) when the probe is no longer ours or the
        job no longer live."""
        job = tile.job
        if _s(self.r.hget(k_job(job), "probe") or "") != "pending":
            return False
        mapping = {i: repr(float(c)) for i, c in enumerate(costs)}
        items = list(mapping.items())
        for a in range(0, len(items), QUEUE_BATCH):
            self.r.hset(k_cost(job), mapping=dict(items[a : a + QUEUE_BATCH]))
        order = by_cost(dict(enumerate(map(float, costs))))
        if not self.queue_in_order(job, tile.rev, 1, order):
            return False
        args = [job, tile.entry, consumer, tile.rev, repr(float(sum(costs))), repr(time.time())]
        return bool(self._probe(keys=[k_job(job), k_tiles(job)], args=args))

    def start_next_pass(self, job: str, after: int, now: float) -> int:
        """After pass `after` of a progressive job: start the next pass and queue its tiles by
        their predicted cost, most expensive first. Returns the tiles queued; 0 when every tile
        is settled (the job's image is final), -1 when no pass starts (next_pass.lua)."""
        keys = [k_job(job), k_done(job), k_settled(job), k_cost(job), K_ASSEMBLE, K_ACTIVE,
                k_events(job), K_EVENTS]  # fmt: skip
        left = int(self._next_pass(keys=keys, args=[job, after, repr(now)]))
        if left <= 0:
            return left
        costs = {int(k): float(v) for k, v in self.r.hgetall(k_cost(job)).items()}
        settled = {int(t) for t in self.r.smembers(k_settled(job))}
        total = int(self.r.hget(k_job(job), "tiles_total"))
        for t in range(total):  # a tile without a prediction (never expected) still renders
            if t not in settled and t not in costs:
                costs[t] = 0.0
        rev = int(self.r.hget(k_job(job), "revision"))
        return self.queue_in_order(job, rev, after + 1, by_cost(costs))

    def request_finish(self, job: str) -> None:
        """A progressive job ends after its current pass (next_pass.lua reads `finishing`)."""
        self.r.hset(k_job(job), "finishing", 1)

    def tile_state(self, job: str, tile: int) -> tuple[bytes | None, bytes | None, bytes | None]:
        """A progressive tile's (state, pixels, samples per pixel) as its last pass left them."""
        p = self.r.pipeline(transaction=False)
        p.hget(k_state(job), tile)
        p.hget(k_pixels(job), tile)
        p.hget(k_spp(job), tile)
        state, pixels, spp = p.execute()
        return state, pixels, spp

    def some_tile_spp(self, job: str, tiles: list[int]) -> list[bytes | None]:
        """The samples per pixel of these tiles of a progressive job (None: not rendered yet)."""
        return self.r.hmget(k_spp(job), tiles) if tiles else []
