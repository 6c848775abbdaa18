"""Operating jobs: pause, resume, priority and name, retry, drain a worker, and the task view.

The operator's side of the farm's Redis protocol (worker/queue.py is the tiles' side; the keys
are worker/keys.py's). Each state change is one Lua script (worker/lua/pause.lua, resume.lua,
patch.lua, retry.lua), atomic against the workers' commits:

- pause: the job leaves rf:active, so no worker takes another of its tiles; tiles being rendered
  finish and count (a paused job is live: commit, the assembler and cancel all take it).
- resume: back to `rendering` (or `queued` if no tile was ever taken) at its current priority.
- patch: priority and name; rf:active too (XX), so the next tile any worker takes sees it.
- retry: a failed job is live again with its committed tiles kept, at a new revision and a new
  stream; the reconciler queues the others afresh (delivery counts from 1).
- drain: the worker's record gets drain = 1; its next heartbeat sees it, and it exits after the
  tile it is rendering.
"""

from __future__ import annotations

from typing import Any

import redis

from tracer.tiles import tile_grid

from .keys import (
    K_ACTIVE,
    K_EVENTS,
    K_FINISHED,
    K_WORKERS,
    k_alive,
    k_blocked,
    k_done,
    k_errors,
    k_events,
    k_fails,
    k_job,
    k_scan,
    k_seen,
    k_tile_log,
    k_tiles,
    k_worker,
)
from .queue import GROUP, SCAN_COUNT, Queue, Script, now_s

TILE_STATES = ("queued", "rendering", "done", "failed")


def _s(x) -> str:
    return x.decode() if isinstance(x, bytes) else str(x)


class JobControls:
    """The operator's actions on one farm (the API's Queue's Redis client)."""

    def __init__(self, queue: Queue) -> None:
        self.q = queue
        self.r = queue.r
        self._pause = Script(self.r, "pause")
        self._resume = Script(self.r, "resume")
        self._patch = Script(self.r, "patch")
        self._retry = Script(self.r, "retry")

    # -- jobs -----------------------------------------------------------------------------------
    def pause(self, job: str) -> str:
        """The status after: `paused`, or the status that did not allow it."""
        keys = [k_job(job), k_events(job), K_EVENTS, K_ACTIVE]
        return _s(self._pause(keys=keys, args=[job, repr(now_s())]))

    def resume(self, job: str) -> str:
        keys = [k_job(job), k_events(job), K_EVENTS, K_ACTIVE]
        return _s(self._resume(keys=keys, args=[job, repr(now_s())]))

    def patch(self, job: str, priority: int | None = None, name: str | None = None) -> bool:
        """A new priority and/or name; False if there is no such job."""
        args = [job, "" if priority is None else int(priority), "1" if name is not None else "",
                name or ""]  # fmt: skip
        return bool(self._patch(keys=[k_job(job), K_ACTIVE], args=args))

    def retry(self, job: str) -> str:
        """A failed job live again (the reconciler queues its missing tiles). The status after."""
        keys = [k_job(job), k_tiles(job), k_events(job), K_EVENTS, K_ACTIVE, K_FINISHED,
                k_scan(job), k_seen(job), k_fails(job), k_blocked(job)]  # fmt: skip
        status = _s(self._retry(keys=keys, args=[job, repr(now_s())]))
        if status in ("queued", "rendering"):
            self.q.reconcile(job)  # the first batch at once; the assembler's pass does the rest
        return status

    def waiting(self, limit: int = 200) -> dict[str, str]:
        """job → the job it is queued behind: a live job with tiles no worker has taken, while
        a job ahead of it in the workers' order (priority, then age) has such tiles too, gets
        no new tile until that one's are all taken. Looks at the first `limit` live jobs."""
        jobs = self.q.active_jobs(limit=limit)
        if len(jobs) < 2:
            return {}
        p = self.r.pipeline(transaction=False)
        for j in jobs:
            p.xlen(k_tiles(j))
            p.xpending(k_tiles(j), GROUP)
        replies = p.execute(raise_on_error=False)
        out, ahead = {}, None
        for i, j in enumerate(jobs):
            length, pending = replies[2 * i], replies[2 * i + 1]
            if isinstance(length, Exception) or isinstance(pending, Exception):
                continue
            if int(length) - int(pending["pending"]) <= 0:
                continue  # nothing left to take: it waits for nobody, holds nobody back
            if ahead is None:
                ahead = j
            else:
                out[j] = ahead
        return out

    # -- workers --------------------------------------------------------------------------------
    def drain(self, worker: str) -> str | None:
        """Ask a live worker to stop after its current tile: "draining", "gone" (known but not
        alive), or None for a worker never seen."""
        if self.r.zscore(K_WORKERS, worker) is None:
            return None
        if not self.r.exists(k_alive(worker)):
            return "gone"
        self.r.hset(k_worker(worker), "drain", "1")
        return "draining"

    # -- the task view --------------------------------------------------------------------------
    def tile_detail(self, rec: dict[str, Any]) -> list[dict[str, Any]]:
        """Every tile of the job: index, rect, state, worker, attempts, render seconds, last
        error. Reads the job's done set, commit log, errors and pending entries (bounded
        scans); a tile neither committed, being rendered nor failed is queued."""
        job = rec["id"]
        rects = tile_grid(rec["width"], rec["height"], rec["tile_size"])
        done = {int(t) for t in self.r.sscan_iter(k_done(job), count=SCAN_COUNT)}
        log = {int(k): _s(v) for k, v in self.r.hscan_iter(k_tile_log(job), count=SCAN_COUNT)}
        errors = {int(k): _s(v) for k, v in self.r.hscan_iter(k_errors(job), count=SCAN_COUNT)}
        running = self._running(job)
        failed_job = rec["status"] == "failed"
        out = []
        for i, r in enumerate(rects):
            row: dict[str, Any] = {
                "tile": i, "rect": [r.x0, r.y0, r.x1, r.y1], "state": "queued", "worker": None,
                "attempts": 0, "seconds": None, "error": None,
            }  # fmt: skip
            if i in errors:
                worker, deliveries, error = (errors[i].split("\t", 2) + ["", ""])[:3]
                row.update(worker=worker or None, attempts=int(deliveries or 0), error=error)
                if failed_job and i not in done:
                    row["state"] = "failed"
            if i in done:
                worker, seconds, deliveries = (log.get(i, "").split("\t") + ["", "", ""])[:3]
                row.update(state="done", worker=worker or row["worker"],
                           seconds=float(seconds) if seconds else None,
                           attempts=int(deliveries) if deliveries else row["attempts"])  # fmt: skip
            elif i in running and not failed_job:
                worker, deliveries = running[i]
                row.update(state="rendering", worker=worker, attempts=deliveries)
            out.append(row)
        return out

    def _running(self, job: str) -> dict[int, tuple[str, int]]:
        """tile index → (consumer, deliveries) of the job's pending stream entries."""
        stream = k_tiles(job)
        try:
            pending = self.r.xpending_range(stream, GROUP, "-", "+", 10_000)
        except redis.ResponseError:  # no stream or group (a finished job)
            return {}
        if not pending:
            return {}
        ids = [p["message_id"] for p in pending]
        p = self.r.pipeline(transaction=False)
        for i in ids:
            p.xrange(stream, i, i)
        out = {}
        for info, entries in zip(pending, p.execute(), strict=True):
            if entries:
                fields = {_s(k): _s(v) for k, v in entries[0][1].items()}
                out[int(fields["tile"])] = (_s(info["consumer"]), int(info["times_delivered"]))
        return out
