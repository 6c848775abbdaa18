"""The assembler: stitches jobs whose tiles are all committed into image files, marks them done.

It also reconciles every couple of seconds (re-queueing tiles lost from the streams), deletes
finished jobs older than the retention time (job_ttl_s), a bounded batch per round, and samples
the farm's throughput history (worker/history.py: one sample per period between all the API
processes, whose assemblers all try a few times a period). It is
idempotent: files are written atomically (temp file, then rename) before `mark_done`, which only
a live job accepts, so two assemblers, or a restart mid-assembly, only rewrite the same bytes.
"""

from __future__ import annotations

import logging
import shutil
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import redis

from tracer.imageio import ImageWriter
from tracer.tiles import tile_grid
from worker.history import ATTEMPTS, History
from worker.queue import LIVE, Queue, Status, now_s

from .imaging import image_path, job_dir, stitch_band

log = logging.getLogger("rayfarm.assembler")
INT32_MAX = 2**31 - 1
SWEEP_BATCH = 100  # expired jobs deleted per round at most


class _TilesGone(Exception):
    def __init__(self, tiles: list[int]):
        super().__init__(tiles)
        self.tiles = tiles


class Assembler:
    """`run(stop)` loops until `stop` is set; `assemble(job)` does one job."""

    def __init__(
        self,
        queue: Queue,
        data_dir: Path,
        interval_s: float = 0.25,
        reconcile_s: float = 2.0,
        job_ttl_s: float = 0.0,
        history: History | None = None,
    ) -> None:
        self.queue = queue
        self.data_dir = Path(data_dir)
        self.interval_s = interval_s
        self.reconcile_s = reconcile_s
        self.job_ttl_s = job_ttl_s  # finished jobs older than this are deleted (0: never)
        self.history = history  # the throughput history it samples (None: none)
        self.assembled = 0  # jobs this instance marked done
        self.expired = 0  # jobs this instance deleted as expired

    def run(self, stop: threading.Event) -> None:
        last_reconcile = last_sample = float("-inf")
        while not stop.is_set():
            try:
                h = self.history
                if h is not None and time.monotonic() - last_sample >= h.period_s / ATTEMPTS:
                    last_sample = time.monotonic()
                    h.sample()
                if time.monotonic() - last_reconcile >= self.reconcile_s:
                    requeued = self.queue.reconcile_all()
                    last_reconcile = time.monotonic()
                    if requeued:
                        log.warning("re-queued %d lost tiles", requeued)
                    self.sweep()
                for job in self.queue.to_assemble():
                    if stop.is_set():
                        break
                    self._assemble_logged(job)
            except redis.RedisError as exc:
                log.warning("Redis unavailable (%s); retrying", exc)
                stop.wait(1.0)
            except Exception:  # never let the thread die
                log.exception("assembler loop failed; retrying")
                stop.wait(1.0)
            try:  # the last commit of a job wakes us at once; interval_s bounds the wait
                self.queue.wait_assemble(self.interval_s)
            except redis.RedisError:
                stop.wait(self.interval_s)

    def _assemble_logged(self, job: str) -> None:
        try:
            self.assemble(job)
        except redis.RedisError:
            raise
        except OSError:  # disk trouble: keep the job for the next round
            log.exception("job %s: cannot write its image; will retry", job)

    def assemble(self, job: str) -> str:
        """Stitch and write the job's images, then mark it done (a progressive job with passes
        to go: start the next). Returns what happened: done, next pass, incomplete, gone,
        failed or the job's (finished) status."""
        rec = self.queue.job(job)
        if rec is None:
            return "gone"
        if rec["status"] not in LIVE:
            return rec["status"]
        total = rec["tiles_total"]
        if self.queue.committed_count(job) < total:
            self.queue.reconcile(job)  # re-queues whatever is missing
            return "incomplete"
        if rec["progressive"] and rec["pass"] < rec["passes"] and not rec["finishing"]:
            # a pass is over: the next one, its tiles most expensive first (worker/schedule.py)
            if self.queue.start_next_pass(job, rec["pass"], now_s()) > 0:
                log.info("job %s: pass %d of %d done", job, rec["pass"], rec["passes"])
                return "next pass"
            rec = self.queue.job(job)  # settled early, told to finish, or started elsewhere
            if rec is None or self.queue.committed_count(job) < total:
                return "incomplete"
        width, height, size = rec["width"], rec["height"], rec["tile_size"]
        missing = sorted(set(range(total)) - self.queue.pixel_tiles(job))
        if missing:  # committed, but their pixels are gone: render them again, never black
            return self._repair(job, missing)
        folder = job_dir(self.data_dir, job)
        folder.mkdir(parents=True, exist_ok=True)
        meta = _metadata(rec)
        try:
            gone = self._write(job, width, height, size, meta)
        except ValueError as exc:  # a tile buffer of the wrong size
            log.error("job %s: %s", job, exc)
            self.queue.fail(job, f"assembly failed: {exc}")
            return "failed"
        if gone:  # pixels deleted while the files were being written
            return self._repair(job, gone)
        status = self.queue.mark_done(job)
        if status != Status.DONE:  # cancelled or failed meanwhile (or deleted): no images
            shutil.rmtree(folder, ignore_errors=True)
            return status
        self.assembled += 1
        log.info("job %s assembled (%dx%d, %d tiles)", job, width, height, total)
        return "done"

    def _write(self, job: str, width: int, height: int, size: int, meta: dict) -> list[int]:
        """Both image files, one row of tiles at a time (its pixels read in one HMGET, pasted
        into one band): the API holds one band of the image, never the whole of a big job.
        Returns the tiles found missing (then no file is written)."""
        grid = tile_grid(width, height, size)
        cols = -(-width // size)
        paths = (image_path(self.data_dir, job, "exr"), image_path(self.data_dir, job, "png"))
        try:
            # the two files of a band at once: OpenImageIO encodes without the GIL (1280x1024 of
            # random pixels, medians of 5: 0.41 s, 0.57 s in turn; the whole-image assembler
            # before it 0.47 s)
            with ImageWriter(paths[0], width, height, meta) as exr, \
                    ImageWriter(paths[1], width, height, meta) as png, \
                    ThreadPoolExecutor(1) as pool:  # fmt: skip
                for first in range(0, len(grid), cols):
                    row = grid[first : first + cols]
                    data = self.queue.some_tile_pixels(job, list(range(first, first + len(row))))
                    gone = [first + k for k, d in enumerate(data) if d is None]
                    if gone:
                        raise _TilesGone(gone)
                    band = stitch_band(row, data, first, width)
                    done = pool.submit(png.write_rows, row[0].y0, band)
                    exr.write_rows(row[0].y0, band)
                    done.result()
        except _TilesGone as exc:  # the writers removed their temp files
            return exc.tiles
        return []

    def _repair(self, job: str, missing: list[int]) -> str:
        n = self.queue.uncommit_missing(job, missing)
        log.error("job %s: %d committed tiles have no pixels (%s); re-queued", job, n,
                  missing[:10])  # fmt: skip
        self.queue.reconcile(job)
        return "incomplete"

    def sweep(self) -> int:
        """Delete up to SWEEP_BATCH jobs finished more than job_ttl_s ago, with their files."""
        if self.job_ttl_s <= 0:
            return 0
        n = 0
        for job in self.queue.expired_jobs(now_s() - self.job_ttl_s, SWEEP_BATCH):
            if self.queue.delete(job):
                shutil.rmtree(job_dir(self.data_dir, job), ignore_errors=True)
                n += 1
        if n:
            self.expired += n
            log.info("deleted %d jobs finished more than %g s ago", n, self.job_ttl_s)
        return n


def _metadata(rec: dict) -> dict:
    """Image attributes like `rayfarm render` writes, plus the job's own."""
    rays = rec["rays"]
    return {
        "rayfarm:scene_hash": rec["scene"],
        "rayfarm:spp": rec["spp"],
        "rayfarm:max_depth": rec["max_depth"],
        "rayfarm:rays": rays if rays <= INT32_MAX else float(rays),
        "rayfarm:worker_seconds": float(rec["worker_seconds"]),
        "rayfarm:job": rec["id"],
        "rayfarm:tile_size": rec["tile_size"],
    }


def start_assembler(assembler: Assembler) -> tuple[threading.Thread, threading.Event]:
    """Run the assembler in a daemon thread; set the returned event to stop it."""
    stop = threading.Event()
    thread = threading.Thread(target=assembler.run, args=(stop,), name="assembler", daemon=True)
    thread.start()
    return thread, stop
