"""The farm past two cores, on paper from measurements: hundreds to a thousand simulated workers
drive one real, private redis-server with the worker protocol's own calls, and the tiles they
"render" are sleeps drawn from a measured distribution (bench/data/seeds_tile_seconds.json,
written by bench/tile_times.py) times a scale.

The simulated workers are bench/sim_worker.py's: the calls worker/loop.py's Worker makes through
worker/queue.py (next_tile with active_jobs, blocked_on, take_new and take_expired, the idle
wait on farm events, the render's liveness check every STOP_CHECK_S, the commit of a payload of
the real size, the heartbeat with its lease renewal every 2 s on a connection of its own), from
asyncio coroutines, a thousand of which fit on two cores. `--threads` runs the real
`worker.loop.Worker` instead, on threads, with one method replaced (`process` sleeps instead of
rendering): the check that both issue the same commands (heavy: ~100 workers here). The
simulated service (the assembler's reads, mark_done, delete, reconcile every 2 s) runs in this
process.

Per configuration (N workers x a tile-length scale), three phases:
  idle: every worker beating and waiting on farm events, no jobs;
  hold: one job of N tiles that never finish, every worker rendering: the per-worker cost of
        heartbeats, renewals and liveness checks; then the job is cancelled;
  busy: seeds-workload jobs (320 tiles each) submitted at once, run to the end.
It reports tiles/s, Redis CPU per tile and per worker-second, commands per tile, the take and
commit latencies workers see, the makespan against the ideal, and Redis's CPU utilisation; then
projects how many workers one Redis serves at given tile lengths.

The simulator's own CPU competes with Redis on this 2-core machine: Redis's CPU is its own
(INFO used_cpu_user + used_cpu_sys), the simulator's is its processes' (psutil), both shown,
with the machine's CPU pressure (/proc/pressure/cpu).

    python bench/farm_sim.py [--runs 100x10 300x10 1000x10 1000x40] [--busy-s 5] [--json F]
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import multiprocessing as mp
import os
import statistics
import sys
import tempfile
import threading
import time
import traceback
from pathlib import Path

import psutil
import redis

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import worker.loop as loop  # noqa: E402
from bench.queue_bench import calls_between, commandstats, redis_cpu_s  # noqa: E402
from bench.sim_worker import run_process, worker_report  # noqa: E402
from worker.keys import K_WORKERS  # noqa: E402
from worker.loop import Worker, WorkerConfig  # noqa: E402
from worker.queue import _SCRIPTS, Queue, Status  # noqa: E402
from worker.redis_server import RedisServer  # noqa: E402

DATA = ROOT / "bench" / "data" / "seeds_tile_seconds.json"
TILE = 64
PAYLOAD = TILE * TILE * 12  # a 64x64 tile's float32 RGB (worker/pixels.py)
SEEDS_W, SEEDS_H = 1280, 1024  # the seeds workload: 20 x 16 tiles of 64
HOLD_S = 3600.0  # the hold phase's tiles: never done before the job is cancelled
WORKERS_PER_PROC = {"threads": 125, "async": 500}
PROJECT_TILE_S = (0.043, 0.17, 0.43, 1.0, 4.3, 10.0)


# -- the pure parts (tests/bench/test_farm_sim.py) ---------------------------------------------
def ideal_makespan(durations: list[float], workers: int) -> tuple[float, float]:
    """(lower bound, greedy bound) of the makespan of these tiles on `workers` workers with no
    coordination cost: no schedule beats max(W / n, longest), and any greedy one (a worker takes
    the next tile whenever it is free, as the farm's do) finishes within W / n + longest."""
    work, longest = math.fsum(durations), max(durations)
    return max(work / workers, longest), work / workers + longest


def fit_tile_cost(cpu_s: float, tiles: int, worker_s: float, cpu_per_worker_s: float) -> float:
    """Redis CPU seconds per tile once the time-proportional cost (heartbeats, renewals,
    liveness checks: cpu_per_worker_s for each of worker_s worker-seconds) is taken out."""
    return max(0.0, cpu_s - cpu_per_worker_s * worker_s) / tiles


def workers_served(tile_cost_s: float, per_worker_s: float, tile_s: float,
                   budget: float = 1.0) -> int:  # fmt: skip
    """How many always-busy workers on tiles of tile_s seconds one Redis core serves within
    `budget` of its CPU: each costs tile_cost_s / tile_s + per_worker_s of CPU per second."""
    return int(budget / (tile_cost_s / tile_s + per_worker_s))


def percentile(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, int(q * len(s)))] if s else float("nan")


# -- the simulated worker ------------------------------------------------------------------------
class SimWorker(Worker):
    """The real worker with `process` sleeping instead of rendering. `seconds`: scene hash ->
    each tile's seconds (the tile index modulo its length)."""

    def __init__(self, queue: Queue, cfg: WorkerConfig, seconds: dict[str, list[float]]):
        super().__init__(queue, cfg, scenes=_NO_SCENES)
        self.seconds = seconds
        self.payload = bytes(PAYLOAD)
        self.take_s: list[float] = []  # next_tile's time when it found a tile
        self.commit_s: list[float] = []
        self.looks = 0  # next_tile calls that found nothing (then the idle wait)

    def next_tile(self):
        t = time.perf_counter()
        tile = super().next_tile()
        if tile is None:
            self.looks += 1
        else:
            self.take_s.append(time.perf_counter() - t)
        return tile

    def process(self, tile) -> str:
        with self._lock:
            self.current = tile
        times = self.seconds[tile.scene]
        seconds = times[tile.tile % len(times)]
        should_stop, end = self._should_stop(tile), time.perf_counter() + seconds
        while (left := end - time.perf_counter()) > 0:  # a render asks between its batches
            time.sleep(min(left, loop.STOP_CHECK_S))
            if left > loop.STOP_CHECK_S and should_stop():
                with self._lock:
                    self.current = None
                    self.tiles_aborted += 1
                return "aborted"
        t = time.perf_counter()
        with self._lock:
            outcome = self.q.commit(tile, self.id, self.payload, 0, seconds)
            self.current = None
        self.commit_s.append(time.perf_counter() - t)
        if outcome == "committed":
            self.tiles_done += 1
            self.busy_s += seconds
        return outcome


_NO_SCENES = object()  # SimWorker renders nothing: no SceneCache


def _worker_proc(url: str, names: list[str], seconds: dict, _payload: int,
                 stop_check_s: float, stop, out) -> None:  # fmt: skip
    loop.STOP_CHECK_S = stop_check_s  # --stop-check-s: what a longer one would save
    logging.basicConfig(level=logging.ERROR)  # not the hold tiles' lost leases
    threading.stack_size(512 * 1024)
    # Queue.from_url's options, with room for every worker's two connections (the idle wait
    # holds one; redis-py 8 caps a pool at 100 by default)
    q = Queue(redis.Redis.from_url(url, health_check_interval=30, socket_timeout=60,
                                   socket_connect_timeout=5, socket_keepalive=True,
                                   max_connections=4 * len(names)))  # fmt: skip
    workers = [SimWorker(q, WorkerConfig(name=n), seconds) for n in names]
    threads = [threading.Thread(target=w.run, name=w.id, daemon=True) for w in workers]
    for t in threads:
        t.start()
    stop.wait()
    for w in workers:
        w.stop()
    for t in threads:
        t.join(timeout=30)
    out.put(worker_report(workers))


# -- the simulated service -----------------------------------------------------------------------
class SimService:
    """The assembler's Redis calls (service/assembler.py: the record, the committed count, the
    pixels' keys, one HMGET per row of tiles, mark_done; reconcile_all every 2 s), then the
    job's deletion at once (retention, early: it keeps Redis's memory bounded). No images."""

    def __init__(self, q: Queue):
        self.q, self.done_at, self.stop = q, {}, threading.Event()

    def run(self) -> None:
        last_reconcile = 0.0
        while not self.stop.is_set():
            if time.monotonic() - last_reconcile >= 2.0:
                self.q.reconcile_all()
                last_reconcile = time.monotonic()
            for job in self.q.to_assemble():
                self.assemble(job)
            self.q.wait_assemble(0.25)

    def assemble(self, job: str) -> None:
        rec = self.q.job(job)
        if rec is None or rec["status"] not in (Status.QUEUED, Status.RENDERING):
            return
        total = rec["tiles_total"]
        if self.q.committed_count(job) < total:
            return
        cols = -(-rec["width"] // rec["tile_size"])
        assert len(self.q.pixel_tiles(job)) == total
        for first in range(0, total, cols):
            data = self.q.some_tile_pixels(job, list(range(first, min(total, first + cols))))
            assert all(d is not None and len(d) == PAYLOAD for d in data)
        self.q.mark_done(job)
        self.done_at[job] = time.perf_counter()
        self.q.delete(job)


# -- one configuration ---------------------------------------------------------------------------
def cpu_pressure_s() -> float:
    """Seconds so far in which some runnable task waited for a CPU (Linux PSI; 0 without it):
    the machine's other load, which slows Redis and the simulator alike."""
    try:
        some = Path("/proc/pressure/cpu").read_text().splitlines()[0]
    except OSError:
        return 0.0
    return int(some.rsplit("total=", 1)[1]) / 1e6


class Meter:
    """Redis's CPU and commands, the simulator's CPU, between start() and stop()."""

    def __init__(self, r, procs: list[psutil.Process]):
        self.r, self.procs = r, procs

    def _sim_cpu(self) -> float:
        total = 0.0
        for p in self.procs:
            with_children = p.cpu_times()
            total += with_children.user + with_children.system
        return total

    def start(self) -> Meter:
        self.t0, self.cpu0, self.sim0 = time.perf_counter(), redis_cpu_s(self.r), self._sim_cpu()
        self.calls0, self.usec0 = commandstats(self.r), commandstats(self.r, "usec")
        self.psi0 = cpu_pressure_s()
        return self

    def stop(self) -> dict:
        wall = time.perf_counter() - self.t0
        cpu, sim = redis_cpu_s(self.r) - self.cpu0, self._sim_cpu() - self.sim0
        calls = calls_between(self.calls0, commandstats(self.r))
        usec = calls_between(self.usec0, commandstats(self.r, "usec"))
        return {"wall_s": wall, "redis_cpu_s": cpu, "redis_util": cpu / wall, "sim_cpu_s": sim,
                "sim_util": sim / wall, "calls": calls, "usec": usec,
                "cpu_pressure": (cpu_pressure_s() - self.psi0) / wall}  # fmt: skip


def _wait(cond, timeout: float, what: str) -> None:
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            raise TimeoutError(what)
        time.sleep(0.05)


def _phases(q: Queue, r, procs, n: int, names: list[str], jobs: int, job_tiles: int,
            idle_s: float, busy_s: float):  # fmt: skip
    meter = Meter(r, [psutil.Process(p.pid) for p in procs])
    _log(f"{n} workers starting")
    _wait(lambda: r.zcard(K_WORKERS) == n, 300, "every worker's first heartbeat")
    time.sleep(2 * 2.0)  # the start-up burst over
    _log("idle phase")
    m = meter.start()
    time.sleep(idle_s)
    idle = m.stop()

    hold_job = q.create_job("hold", TILE * n, TILE, TILE)
    _wait(lambda: q.tile_states()["queued"] == 0, 300, "every hold tile taken")
    time.sleep(2.0)
    _log("hold phase")
    m = meter.start()
    time.sleep(idle_s)
    hold = m.stop()
    q.cancel(hold_job)
    sample = names[:: max(1, n // 50)]
    _wait(lambda: not any(r.hget(f"rf:worker:{w}", "current") for w in sample), 120,
          "hold tiles aborted")  # fmt: skip
    time.sleep(2 * 2.0)

    _log(f"busy phase: {jobs} jobs")
    svc = SimService(q)
    svc_thread = threading.Thread(target=svc.run, daemon=True)
    util: list[float] = []
    m = meter.start()
    t0 = time.perf_counter()
    ids = [q.create_job("sim", SEEDS_W, SEEDS_H * job_tiles, TILE) for _ in range(jobs)]
    svc_thread.start()
    last = (time.perf_counter(), redis_cpu_s(r))
    while len(svc.done_at) < jobs:
        time.sleep(1.0)
        now = (time.perf_counter(), redis_cpu_s(r))
        util.append((now[1] - last[1]) / (now[0] - last[0]))
        last = now
        if len(util) % 10 == 0:
            _log(f"{len(svc.done_at)} of {jobs} jobs done, Redis at {100 * util[-1]:.0f} %")
        if now[0] - t0 > 20 * busy_s + 300:
            raise TimeoutError(f"{len(svc.done_at)} of {jobs} jobs done")
    makespan = max(svc.done_at.values()) - t0
    busy = m.stop()
    svc.stop.set()
    svc_thread.join(timeout=10)
    assert set(svc.done_at) == set(ids)
    return idle, hold, busy, makespan, util


def _log(msg: str) -> None:
    print(f"    {time.strftime('%H:%M:%S')} {msg}", file=sys.stderr, flush=True)


def run_config(n: int, scale: float, busy_s: float, idle_s: float, seconds: list[float],
               job_tiles: int = 1, stop_check_s: float = loop.STOP_CHECK_S,
               mode: str = "async") -> dict:  # fmt: skip
    """n workers, tiles of the measured seconds x scale; jobs of job_tiles x 320 tiles, as many
    as make about busy_s seconds of work for n workers."""
    times = [s * scale for s in seconds]
    per_job = sum(times) * job_tiles
    jobs = max(1, round(n * busy_s / per_job))
    procs_n = max(1, math.ceil(n / WORKERS_PER_PROC[mode]))
    ctx = mp.get_context("fork")
    with tempfile.TemporaryDirectory() as tmp, RedisServer(Path(tmp)) as srv:
        r = srv.client()
        q = Queue.from_url(srv.url)
        q.put_scene("sim", "{}", {})
        q.put_scene("hold", "{}", {})
        for text in _SCRIPTS.values():  # the light workers call EVALSHA only
            r.script_load(text)
        stop, out = ctx.Event(), ctx.Queue()
        names = [f"sim-{i:04d}" for i in range(n)]
        scenes = {"sim": times, "hold": [HOLD_S]}
        if mode == "threads":
            target, head = _worker_proc, (srv.url,)
        else:
            target, head = run_process, (srv.host, srv.port)
        procs = [ctx.Process(target=target, daemon=True,
                             args=(*head, names[k::procs_n], scenes, PAYLOAD, stop_check_s, stop,
                                   out)) for k in range(procs_n)]  # fmt: skip
        for p in procs:
            p.start()
        try:
            idle, hold, busy, makespan, util = _phases(q, r, procs, n, names, jobs, job_tiles,
                                                       idle_s, busy_s)  # fmt: skip
            stop.set()
            results = [out.get(timeout=300) for _ in procs]
        except BaseException:
            traceback.print_exc()
            raise
        finally:
            stop.set()
            for p in procs:
                p.join(timeout=30)
                if p.is_alive():
                    p.terminate()
    tiles = jobs * 320 * job_tiles
    take = [x for res in results for x in res["take_s"]]
    commit = [x for res in results for x in res["commit_s"]]
    lower, greedy = ideal_makespan(times * (jobs * job_tiles), n)
    work = sum(times) * jobs * job_tiles
    per_worker_s = hold["redis_cpu_s"] / (n * hold["wall_s"])
    idle_per_worker_s = idle["redis_cpu_s"] / (n * idle["wall_s"])
    # the busy phase's worker-seconds not rendering were idle looks (a lower bound on their cost)
    idle_worker_s = max(0.0, n * busy["wall_s"] - work)
    tile_cost = fit_tile_cost(busy["redis_cpu_s"] - idle_per_worker_s * idle_worker_s, tiles,
                              work, per_worker_s)  # fmt: skip
    return {
        "workers": n, "scale": scale, "procs": procs_n, "stop_check_s": stop_check_s, "mode": mode,
        "jobs": jobs, "tiles": tiles,
        "mean_tile_s": statistics.fmean(times), "max_tile_s": max(times),
        "idle": idle, "hold": hold, "busy": busy,
        "tiles_per_s": tiles / makespan,
        "redis_cpu_ms_per_tile": 1000 * busy["redis_cpu_s"] / tiles,
        "redis_tile_cost_ms": 1000 * tile_cost,
        "redis_ms_per_worker_s": 1000 * per_worker_s,
        "redis_ms_per_idle_worker_s": 1000 * idle_per_worker_s,
        "calls_per_tile": sum(busy["calls"].values()) / tiles,
        "calls_per_tile_by_cmd": {k: round(v / tiles, 2) for k, v in sorted(busy["calls"].items())},
        "usec_per_tile_by_cmd": {k: round(v / tiles, 1) for k, v in sorted(busy["usec"].items())},
        "calls_per_worker_s_rendering": sum(hold["calls"].values()) / (n * hold["wall_s"]),
        "calls_per_worker_s_idle": sum(idle["calls"].values()) / (n * idle["wall_s"]),
        "take_ms": {"median": 1000 * percentile(take, 0.5), "mean": 1000 * statistics.fmean(take),
                    "p99": 1000 * percentile(take, 0.99)},
        "commit_ms": {"median": 1000 * percentile(commit, 0.5),
                      "mean": 1000 * statistics.fmean(commit),
                      "p99": 1000 * percentile(commit, 0.99)},
        "idle_looks": sum(res["looks"] for res in results),
        "makespan_s": makespan, "ideal_lower_s": lower, "ideal_greedy_s": greedy,
        "utilisation": work / (n * makespan),
        "redis_util_peak": max(util) if util else busy["redis_util"],
    }  # fmt: skip


# -- the report ----------------------------------------------------------------------------------
def report(rows: list[dict], load: list[float]) -> None:
    print(f"load average at start {load[0]:.2f}, at the end {os.getloadavg()[0]:.2f}; Redis and "
          f"the simulator share {os.cpu_count()} cores; liveness check every "
          f"{rows[0]['stop_check_s']:g} s")  # fmt: skip
    print(
        f"{'workers':>7} {'tile s':>6} {'jobs':>4} {'tiles/s':>7} {'redis ms/tile':>13} "
        f"{'tile cost':>9} {'cmds/tile':>9} {'take ms':>13} {'commit ms':>13} "
        f"{'makespan':>8} {'ideal':>11} {'busy':>5} {'redis cpu':>11} {'sim cpu':>7} {'psi':>4}"
    )
    for x in rows:
        print(f"{x['workers']:>7} {x['mean_tile_s']:>6.2f} {x['jobs']:>4} {x['tiles_per_s']:>7.0f} "
              f"{x['redis_cpu_ms_per_tile']:>13.3f} {x['redis_tile_cost_ms']:>9.3f} "
              f"{x['calls_per_tile']:>9.1f} "
              f"{x['take_ms']['median']:>5.1f} /{x['take_ms']['p99']:>6.1f} "
              f"{x['commit_ms']['median']:>5.1f} /{x['commit_ms']['p99']:>6.1f} "
              f"{x['makespan_s']:>7.1f}s {x['ideal_lower_s']:>5.1f}-{x['ideal_greedy_s']:<5.1f} "
              f"{100 * x['utilisation']:>4.0f}% "
              f"{100 * x['busy']['redis_util']:>4.0f}%/{100 * x['redis_util_peak']:>4.0f}% "
              f"{100 * x['busy']['sim_util']:>6.0f}% "
              f"{100 * x['busy']['cpu_pressure']:>3.0f}%")  # fmt: skip
    print(
        "(tile s: mean simulated tile; redis ms/tile: all of Redis's CPU in the busy phase per "
        "tile; tile cost: less the time-proportional part; take/commit ms: median / p99 as "
        "the workers saw them; ideal: lower bound - greedy bound; busy: tile work / (workers x "
        "makespan); redis cpu: mean / peak second; sim cpu: the simulator's processes; psi: share "
        "of the time some task waited for a CPU, /proc/pressure/cpu)"
    )
    print(
        f"{'workers':>7} {'idle: cmds/s':>12} {'ms/s':>6} {'rendering: cmds/s':>17} {'ms/s':>6}"
        "   (per worker; Redis CPU ms per worker-second)"
    )
    for x in rows:
        print(f"{x['workers']:>7} {x['calls_per_worker_s_idle']:>12.2f} "
              f"{x['redis_ms_per_idle_worker_s']:>6.3f} {x['calls_per_worker_s_rendering']:>17.2f} "
              f"{x['redis_ms_per_worker_s']:>6.3f}")  # fmt: skip
    last = rows[-1]
    print(f"commands per tile, {last['workers']} workers:",
          json.dumps(last["calls_per_tile_by_cmd"]))  # fmt: skip
    top = sorted(last["usec_per_tile_by_cmd"].items(), key=lambda kv: -kv[1])[:10]
    execute = sum(last["usec_per_tile_by_cmd"].values()) / 1000
    print(f"Redis executing commands, ms per tile: {execute:.3f} of "
          f"{last['redis_cpu_ms_per_tile']:.3f}"
          " (the rest: reading, parsing, replying, the event loop); the most, us per tile:",
          ", ".join(f"{k} {v:g}" for k, v in top))  # fmt: skip
    cost = statistics.median(x["redis_tile_cost_ms"] for x in rows) / 1000
    per_w = statistics.median(x["redis_ms_per_worker_s"] for x in rows) / 1000
    print(
        f"projection (median tile cost {1000 * cost:.3f} ms, {1000 * per_w:.3f} ms per "
        f"rendering worker-second): workers one Redis core serves at 100 % / 70 % of its CPU"
    )
    for t in PROJECT_TILE_S:
        print(
            f"  tiles of {t:>6.3f} s: {workers_served(cost, per_w, t):>7} / "
            f"{workers_served(cost, per_w, t, 0.7):>7}"
        )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--runs",
        nargs="+",
        default=["100x10", "300x10", "1000x10", "1000x40"],
        help="WORKERSxSCALE: workers, and the factor on the measured tile seconds",
    )
    ap.add_argument("--busy-s", type=float, default=5.0, help="tile work per worker, seconds")
    ap.add_argument("--idle-s", type=float, default=6.0, help="the idle and hold windows")
    ap.add_argument("--job-tiles", type=int, default=1, help="jobs of this many x 320 tiles")
    ap.add_argument(
        "--stop-check-s",
        type=float,
        default=loop.STOP_CHECK_S,
        help="how often a render asks whether its job is live (worker/loop.py's)",
    )
    ap.add_argument(
        "--threads",
        action="store_true",
        help="the real worker.loop.Worker on threads (heavy: ~100 workers here)",
    )
    ap.add_argument("--data", default=str(DATA))
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    seconds = json.loads(Path(args.data).read_text())["seconds"]
    load = list(os.getloadavg())
    rows = []
    for spec in args.runs:
        n, scale = spec.split("x")
        rows.append(run_config(int(n), float(scale), args.busy_s, args.idle_s, seconds,
                               args.job_tiles, args.stop_check_s,
                               "threads" if args.threads else "async"))  # fmt: skip
        print(f"  {spec}: done ({rows[-1]['makespan_s']:.1f} s)", flush=True)
    report(rows, load)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
