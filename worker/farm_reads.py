"""The farm's numbers read from Redis for /metrics and the tests: jobs by status, the farm's
counters, outstanding tiles by state, dead letters; and the events streams. A base of
worker.queue.Queue (the read side of the same protocol; the keys are worker/keys.py's)."""

from __future__ import annotations

from .keys import (
    ALL_JOBS,
    GROUP,
    K_DEAD,
    K_EVENTS,
    K_FINISHED,
    K_STATS,
    k_done,
    k_events,
    k_job,
    k_pixels,
    k_tiles,
)


def _s(x) -> str:
    return x.decode() if isinstance(x, bytes) else str(x)


class FarmReads:
    """Needs `self.r` (a redis client), `self.job_ids` and `self.active_jobs` (Queue's)."""

    def job_counts(self, limit: int = 100_000) -> dict[str, int]:
        """Jobs per status (one pipelined HGET per job)."""
        ids = self.job_ids(limit=limit)
        p = self.r.pipeline(transaction=False)
        for j in ids:
            p.hget(k_job(j), "status")
        counts: dict[str, int] = {}
        for st in p.execute() if ids else []:
            if st is not None:
                counts[_s(st)] = counts.get(_s(st), 0) + 1
        return counts

    def pixel_tiles(self, job: str) -> set[int]:
        """The indices of the tiles whose pixels are stored (HKEYS: the keys only, never the
        pixels; a job has at most the API's max_tiles)."""
        return {int(k) for k in self.r.hkeys(k_pixels(job))}

    def committed_count(self, job: str) -> int:
        return int(self.r.scard(k_done(job)))

    def expired_jobs(self, finished_before_s: float, limit: int = 100) -> list[str]:
        """Up to `limit` jobs that finished before the given time (epoch s), oldest first."""
        ids = self.r.zrangebyscore(K_FINISHED, "-inf", int(finished_before_s * 1000), 0, limit)
        return [_s(j) for j in ids]

    def stats(self) -> dict[str, float]:
        return {_s(k): float(v) for k, v in self.r.hgetall(K_STATS).items()}

    def queue_depth(self) -> int:
        """Outstanding tiles (queued or being rendered) over all live jobs."""
        p = self.r.pipeline(transaction=False)
        jobs = self.active_jobs(limit=ALL_JOBS)
        for j in jobs:
            p.xlen(k_tiles(j))
        return int(sum(p.execute())) if jobs else 0

    def tile_states(self) -> dict[str, int]:
        """Outstanding tiles of the live jobs by state: queued (no worker has it) and rendering
        (a worker's lease: pending in the consumer group)."""
        jobs = self.active_jobs(limit=ALL_JOBS)
        p = self.r.pipeline(transaction=False)
        for j in jobs:
            p.xlen(k_tiles(j))
            p.xpending(k_tiles(j), GROUP)
        got = p.execute(raise_on_error=False) if jobs else []
        total = sum(n for n in got[0::2] if isinstance(n, int))
        rendering = sum(x["pending"] for x in got[1::2] if isinstance(x, dict))
        return {"queued": total - rendering, "rendering": rendering}

    def dead_letters(self, count: int = 100) -> list[dict]:
        return [{_s(k): _s(v) for k, v in f.items()} | {"id": _s(i)}
                for i, f in self.r.xrevrange(K_DEAD, count=count)]  # fmt: skip

    # -- events ---------------------------------------------------------------------------------
    def last_event_id(self, job: str | None = None) -> str:
        """The newest event's id ("0-0" for none): where a new listener starts."""
        last = self.r.xrevrange(k_events(job) if job else K_EVENTS, count=1)
        return _s(last[0][0]) if last else "0-0"

    def events(self, job: str | None, last_id: str = "0-0", block_ms: int = 15_000):
        """[(event id, {field: value})] after last_id, waiting up to block_ms."""
        key = k_events(job) if job else K_EVENTS
        res = self.r.xread({key: last_id}, count=500, block=block_ms)
        return [(_s(i), {_s(k): _s(v) for k, v in f.items()}) for _, es in res or [] for i, f in es]

    def events_of(self, cursors: dict[str | None, str], block_ms: int | None = None) -> dict:
        """Several events streams in one XREAD: {job (None: the farm's): last id} → {job:
        [(event id, {field: value})]} for those with events after their id, waiting up to
        block_ms for any. The API's one stream reader (service/streams.py) waits here."""
        keys = {(k_events(j) if j else K_EVENTS): j for j in cursors}
        res = self.r.xread({k_events(j) if j else K_EVENTS: c for j, c in cursors.items()},
                           count=500, block=block_ms)  # fmt: skip
        return {keys[_s(key)]: [(_s(i), {_s(k): _s(v) for k, v in f.items()}) for i, f in es]
                for key, es in res or [] if es}  # fmt: skip
