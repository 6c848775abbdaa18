"""The worker: take a tile, render it, commit it exactly once; repeat until told to stop.

CPU-bound rendering runs on the main thread; a daemon thread renews the tile's lease and writes
the heartbeat, so a long render never lets the lease lapse (numpy and Embree release the GIL).
Between batches of samples the render asks whether the tile's job is still live (at most every
STOP_CHECK_S): a cancelled job's tile is dropped within a fraction of a second, not rendered to
the end. Redis being unreachable, busy (a long script), loading, or refusing the credentials is
waited out with capped exponential backoff and jitter, never an exit and never a busy loop.
"""

from __future__ import annotations

import logging
import os
import random
import signal
import socket
import threading
import time
from dataclasses import dataclass, replace

import redis

from tracer import native
from tracer.cost import probe_costs
from tracer.progressive import next_samples, render_pass
from tracer.render import RenderStopped, render_tile
from tracer.tiles import tile_grid
from tracer.whitted import RAY_KINDS, new_stats

from .pixels import decode_state, encode_pixels, encode_spp, encode_state
from .queue import (
    ALIVE_BEATS,
    BLOCK_AFTER,
    HEARTBEAT_S,
    LEASE_MS,
    MAX_DELIVERIES,
    PROBE,
    Queue,
    Tile,
)
from .scene_cache import SceneCache

log = logging.getLogger("rayfarm.worker")
STOP_CHECK_S = 0.2  # how often a render looks whether its job is still live
# Redis errors a worker waits out: the server restarting, loading its AOF, busy with a long
# script, or (a password being rotated) refusing the credentials; ConnectionError covers
# AuthenticationError (NOAUTH, WRONGPASS) and BusyLoadingError (LOADING) in redis-py
RETRY_ERRORS = (redis.ConnectionError, redis.TimeoutError)
RETRY_REPLIES = ("BUSY", "NOAUTH", "WRONGPASS", "LOADING", "MASTERDOWN", "READONLY")


def retryable(exc: BaseException) -> bool:
    """Whether a Redis error is one to wait out (the others are bugs, and end the worker)."""
    if isinstance(exc, RETRY_ERRORS):
        return True
    return isinstance(exc, redis.ResponseError) and str(exc).startswith(RETRY_REPLIES)


def redis_trouble(exc: BaseException) -> str:
    """What a retryable Redis error means, for the log."""
    if isinstance(exc, redis.AuthenticationError) or str(exc).startswith(("NOAUTH", "WRONGPASS")):
        return "Redis refused the credentials"
    if str(exc).startswith("BUSY"):
        return "Redis is busy"
    return "Redis unreachable"


class Backoff:
    """Capped exponential backoff with jitter: base, 2·base, 4·base ... cap, each drawn from
    [d/2, d] so that workers restarted together do not retry together."""

    def __init__(self, base_s: float = 0.5, cap_s: float = 10.0):
        self.base_s, self.cap_s, self.failures = base_s, cap_s, 0

    def next(self) -> float:
        d = min(self.cap_s, self.base_s * 2**self.failures)
        self.failures = min(self.failures + 1, 30)
        return random.uniform(d / 2, d)

    def reset(self) -> None:
        self.failures = 0


@dataclass
class WorkerConfig:
    lease_ms: int = LEASE_MS  # a tile idle this long is taken by another worker
    heartbeat_s: float = HEARTBEAT_S  # heartbeat and lease-renewal period
    max_deliveries: int = MAX_DELIVERIES  # a tile delivered more often is dead-lettered
    poll_s: float = 0.25  # longest idle wait between looks for work (a farm event ends it)
    retry_max_s: float = 10.0  # the longest wait between retries of an unusable Redis
    name: str | None = None  # consumer name; default host-pid


class Worker:
    """One consumer of the tile streams. `scenes`: a SceneCache shared with the process's other
    workers (`run_workers`), which then closes it; by default the worker's own."""

    def __init__(self, queue: Queue, config: WorkerConfig | None = None,
                 scenes: SceneCache | None = None):  # fmt: skip
        self.q = queue
        self.cfg = config or WorkerConfig()
        self.host = socket.gethostname()
        self.id = self.cfg.name or f"{self.host}-{os.getpid()}"
        self._own_scenes = scenes is None
        self.scenes = scenes if scenes is not None else SceneCache(queue)
        self.current: Tile | None = None
        self.tiles_done = 0
        self.tiles_aborted = 0  # tiles dropped mid-render: their job was cancelled or re-run
        self.rays = 0
        self.busy_s = 0.0
        self.started = time.time()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._last_reclaim = 0.0
        self._last_event = "$"  # farm events seen (rf:events); "$": only those after we start

    # -- life cycle ------------------------------------------------------------------------------
    def stop(self, *_args) -> None:
        """Finish the current tile, then exit (SIGTERM, SIGINT)."""
        self._stop.set()

    def install_signal_handlers(self) -> None:
        signal.signal(signal.SIGTERM, self.stop)
        signal.signal(signal.SIGINT, self.stop)

    def run(self, max_tiles: int | None = None) -> None:
        beat = threading.Thread(target=self._beat_loop, name="heartbeat", daemon=True)
        log.info("worker %s started; hits stage: %s", self.id, native.describe())
        done = 0
        backoff = Backoff(cap_s=self.cfg.retry_max_s)
        try:
            while not self._stop.is_set():
                try:
                    if not beat.ident:  # the first heartbeat, once Redis answers us
                        self._beat()
                        beat.start()
                    tile = self.next_tile()
                    backoff.reset()
                    if tile is None:  # idle: a farm event (a job queued) ends the wait early
                        self._last_event = self.q.wait_farm_event(self._last_event,
                                                                  self.cfg.poll_s)  # fmt: skip
                        continue
                    self.process(tile)
                except redis.RedisError as exc:
                    # Redis restarting, silent (a cut link: a command's reply times out), busy or
                    # refusing us: leases outlive a short outage, and a commit whose reply was
                    # lost is settled by the protocol (the retaken tile's second result is refused)
                    if not retryable(exc):
                        raise
                    delay = backoff.next()
                    log.warning("%s; retrying in %.1f s (%s: %s)", redis_trouble(exc), delay,
                                type(exc).__name__, exc)  # fmt: skip
                    with self._lock:
                        self.current = None
                    self._stop.wait(delay)
                    continue
                done += 1
                if max_tiles is not None and done >= max_tiles:
                    break
        finally:
            self._stop.set()
            if beat.ident:
                beat.join(timeout=10)  # no heartbeat may land after we say we are gone
            if self._own_scenes:
                self.scenes.close()
            try:
                self.q.worker_gone(self.id, {"tiles_done": self.tiles_done, "rays": self.rays,
                                             "busy_s": repr(self.busy_s)})  # fmt: skip
            except redis.RedisError as exc:  # its alive key expires by itself
                log.warning("%s: could not say goodbye (%s)", redis_trouble(exc), exc)
            log.info("worker %s stopped after %d tiles", self.id, self.tiles_done)

    # -- one tile --------------------------------------------------------------------------------
    def next_tile(self) -> Tile | None:
        jobs = self.q.active_jobs()
        if jobs:  # the jobs whose tiles raised on this worker too often keep it off (blocklist)
            blocked = self.q.blocked_on(self.id, jobs)
            jobs = [j for j in jobs if j not in blocked]
        if not jobs:
            return None
        tile = self.q.take_new(self.id, jobs)
        if tile is None and time.monotonic() - self._last_reclaim > self.cfg.lease_ms / 4000:
            self._last_reclaim = time.monotonic()
            while True:
                tile = self.q.take_expired(self.id, jobs, self.cfg.lease_ms)
                if tile is None or tile.deliveries <= self.cfg.max_deliveries:
                    break
                msg = (f"tile {tile.tile} {tile.rect} was delivered {tile.deliveries} times "
                       f"without a result: its worker died each time")  # fmt: skip
                log.error("job %s: %s", tile.job, msg)
                self.q.dead_letter(tile, self.id, msg)
        return tile

    def process(self, tile: Tile) -> str:
        """Render and commit one tile; returns the commit outcome."""
        with self._lock:
            self.current = tile
        _fault_hook(tile)
        start = time.perf_counter()
        try:
            world = self.scenes.get(tile.scene, tile.job, tile.prepass)
        except redis.RedisError:
            raise
        except Exception as exc:  # the scene does not build: its job fails, once
            log.exception("job %s: the scene does not build", tile.job)
            error = self.scenes.public(str(exc))  # no temp paths of this machine in the job
            self.q.dead_letter(tile, self.id, f"tile {tile.tile} {tile.rect}: {error}")
            with self._lock:
                self.current = None
            return "failed"
        try:
            _raise_hook(tile)
            if tile.tile == PROBE:  # the job's prepass: its tiles, queued by cost
                self._prepass(world, tile, start)
                with self._lock:
                    self.current = None
                return "probed"
            stats = new_stats()
            extra: dict = {}
            if tile.progressive:
                pixels, extra = self._render_pass(world, tile, stats, start)
            else:
                pixels = render_tile(world, tile.rect, stats, self._should_stop(tile))
            seconds = time.perf_counter() - start
            data = encode_pixels(pixels, tile.rect)
        except redis.RedisError:
            raise
        except RenderStopped:  # nothing to acknowledge: the job's stream is gone or re-made
            log.info("job %s tile %d: the job is no longer live; tile aborted", tile.job,
                     tile.tile)  # fmt: skip
            with self._lock:
                self.current = None
                self.tiles_aborted += 1
            return "aborted"
        except Exception as exc:  # tried again elsewhere; this worker kept off after BLOCK_AFTER
            log.exception("job %s tile %d failed", tile.job, tile.tile)
            error = self.scenes.public(str(exc))  # no temp paths of this machine in the job
            outcome = self.q.tile_failed(tile, self.id, f"tile {tile.tile} {tile.rect}: {error}",
                                         self.cfg.lease_ms, self.cfg.max_deliveries)  # fmt: skip
            if outcome == "blocked":
                log.warning("job %s: this worker is kept off it (its tiles failed here %d "
                            "times)", tile.job, BLOCK_AFTER)  # fmt: skip
            with self._lock:
                self.current = None
            return "failed"
        rays = int(sum(stats[k] for k in RAY_KINDS))
        with self._lock:  # no renewal may run between the commit and forgetting the tile
            outcome = self.q.commit(tile, self.id, data, rays, seconds, **extra)
            self.current = None
        if outcome == "committed":
            self.tiles_done += 1
            self.rays += rays
            self.busy_s += seconds
        else:
            log.info("job %s tile %d: result %s, discarded", tile.job, tile.tile, outcome)
        return outcome

    def _prepass(self, world, tile: Tile, start: float) -> None:
        """A job's first task (worker/schedule.py): the World's own per-job results (its
        radiosity solution and photon map, made when this worker built it) stored once for every
        worker,
        each tile's cost estimated (tracer/cost.py), the tiles queued most expensive first."""
        costs = probe_costs(world, tile_grid(tile.x1, tile.y1, self.q.tile_size(tile)))
        data = {}
        if world.radiosity is not None:
            data["radiosity"] = world.radiosity.to_bytes()
        if world.photon_map is not None:
            data["photons"] = world.photon_map.to_bytes()
        digest = self.q.put_prepass(tile.job, data, time.perf_counter() - start)
        if digest:
            self.scenes.keep(tile.scene, digest, world)
        self.q.end_probe(tile, self.id, costs.tolist())

    def _render_pass(self, world, tile: Tile, stats: dict, start: float):
        """A progressive job's tile: its pass from the state the pass before left in Redis.
        Returns its pixels and commit's progressive arguments (state, spp, next_cost: this
        pass's seconds per sample times the samples the next pass will trace)."""
        state = None
        if tile.pass_no > 1:
            raw, pixels, spp = self.q.tile_state(tile.job, tile.tile)
            if raw is None or pixels is None or spp is None:
                raise ValueError(f"pass {tile.pass_no} finds no state of the pass before")
            state = decode_state(raw, pixels, spp, tile.rect)
        out = render_pass(world, tile.rect, tile.pass_no, state, stats, self._should_stop(tile))
        seconds = time.perf_counter() - start
        per_sample = seconds / stats["eye"] if stats["eye"] else 0.0
        extra = {"state": encode_state(out), "spp": encode_spp(out.spp, tile.rect),
                 "next_cost": per_sample * next_samples(world, tile.rect, out)}  # fmt: skip
        return out.pixels, extra

    def _should_stop(self, tile: Tile):
        """The render's should_stop: True once the tile's job is not live at its revision (asked
        of Redis at most every STOP_CHECK_S; Redis trouble is left to the commit)."""
        next_check = time.monotonic() + STOP_CHECK_S

        def should_stop() -> bool:
            nonlocal next_check
            if time.monotonic() < next_check:
                return False
            next_check = time.monotonic() + STOP_CHECK_S
            try:
                return not self.q.tile_live(tile)
            except redis.RedisError:
                return False

        return should_stop

    # -- heartbeat and lease ---------------------------------------------------------------------
    def _beat(self) -> None:
        with self._lock:
            tile = self.current
            if tile is not None and not self.q.renew(tile, self.id):
                log.warning("job %s tile %d: lease lost; this result will be discarded",
                            tile.job, tile.tile)  # fmt: skip
        drain = self.q.heartbeat(
            self.id,
            {
                "host": self.host,
                "pid": os.getpid(),
                "started_at": repr(self.started),
                "current": f"{tile.job}:{tile.tile}" if tile else "",
                "tiles_done": self.tiles_done,
                "tiles_aborted": self.tiles_aborted,
                "rays": self.rays,
                "busy_s": repr(self.busy_s),
                "rays_per_s": repr(self.rays / self.busy_s if self.busy_s else 0.0),
            },
            ttl_s=ALIVE_BEATS * self.cfg.heartbeat_s,
        )
        if drain and not self._stop.is_set():  # POST /workers/{id}/drain
            log.info("worker %s: drained; it stops after the tile it has", self.id)
            self.stop()

    def _beat_loop(self) -> None:
        while not self._stop.wait(self.cfg.heartbeat_s):
            try:
                self._beat()
            except redis.RedisError as exc:  # keep trying; the lease may lapse meanwhile
                log.warning("heartbeat failed: %s (%s: %s)", redis_trouble(exc),
                            type(exc).__name__, exc)  # fmt: skip
            except Exception:
                log.warning("heartbeat failed", exc_info=True)


def run_workers(queue: Queue, config: WorkerConfig, n: int) -> list[Worker]:
    """`rayfarm worker --procs N`: n workers in this process, each a consumer of its own
    (`NAME-1` ... `NAME-n`) on a thread of its own, sharing one SceneCache, so a host holds one
    World of a scene however many tiles it renders at once (the kernel and numpy's big array
    passes release the GIL; docs/benchmarks.md measures this against n processes). SIGTERM or
    SIGINT stops them all after their current tiles. Returns when all have stopped."""
    if n == 1:
        workers = [Worker(queue, config)]
    else:
        base = config.name or f"{socket.gethostname()}-{os.getpid()}"
        scenes = SceneCache(queue)
        workers = [Worker(queue, replace(config, name=f"{base}-{k}"), scenes)
                   for k in range(1, n + 1)]  # fmt: skip

    def stop(*_args) -> None:
        for w in workers:
            w.stop()

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    threads = [threading.Thread(target=w.run, name=w.id) for w in workers[1:]]
    for t in threads:
        t.start()
    try:
        workers[0].run()
    finally:
        stop()
        for t in threads:
            t.join()
        if n > 1:
            workers[0].scenes.close()
    return workers


def _raise_hook(tile: Tile) -> None:
    """Test hook: RAYFARM_FAULT=raise:<tile> (or raise:*) makes this worker's render of that
    tile raise, as a fault of this machine would (a bad host, a library bug hit here only)."""
    fault = os.environ.get("RAYFARM_FAULT", "")
    if fault.startswith("raise:") and fault.split(":", 1)[1] in ("*", str(tile.tile)):
        raise RuntimeError(f"injected fault on tile {tile.tile}")


def _fault_hook(tile: Tile) -> None:
    """Test hook: RAYFARM_FAULT=crash:<tile> makes this process die on that tile (kill -9
    style), so tests can prove dead-lettering with a real crashing worker."""
    fault = os.environ.get("RAYFARM_FAULT", "")
    if fault.startswith("crash:") and str(tile.tile) == fault.split(":", 1)[1]:
        os._exit(70)
