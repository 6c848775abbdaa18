"""The farm's numbers read from Redis for /metrics and the tests: jobs by status, the farm's
counters, outstanding tiles by state, dead letters. A base of worker.queue.Queue (the read side
of the same protocol; the keys are worker/keys.py's)."""

from __future__ import annotations

from .keys import ALL_JOBS, GROUP, K_DEAD, K_STATS, k_job, k_tiles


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
