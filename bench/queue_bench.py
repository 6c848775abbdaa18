"""The queue's own cost: tiles per second through Redis with empty tiles, milliseconds of
coordination per tile, Redis commands and Redis CPU per tile, and what that means for how many
workers one Redis can feed. Prints a table; `python bench/queue_bench.py --json out.json`."""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from worker.queue import Queue  # noqa: E402
from worker.redis_server import RedisServer  # noqa: E402


def _consume(url: str, name: str, pixel_bytes: int, out) -> None:
    """A worker that renders nothing: take, renew once, commit; until the job has no tiles."""
    q = Queue.from_url(url)
    data = bytes(pixel_bytes)
    n, t0 = 0, time.perf_counter()
    while True:
        jobs = q.active_jobs()
        tile = q.take_new(name, jobs) if jobs else None
        if tile is None:
            break
        q.renew(tile, name)  # one lease renewal per tile, as a short render would do
        if q.commit(tile, name, data, 0, 0.0) == "committed":
            n += 1
    out.put((n, time.perf_counter() - t0))


def commandstats(r, field: str = "calls") -> dict[str, int]:
    """Calls (or `usec`, the microseconds spent executing them) per command so far, from INFO
    commandstats: cmdstat_<name> -> number."""
    return {k: int(v[field]) for k, v in r.info("commandstats").items()}


def redis_cpu_s(r) -> float:
    """Redis's own CPU seconds so far, user + system, of its main process (INFO cpu)."""
    cpu = r.info("cpu")
    return float(cpu["used_cpu_sys"]) + float(cpu["used_cpu_user"])


def calls_between(before: dict[str, int], after: dict[str, int]) -> dict[str, int]:
    """The commands called between two commandstats() readings (INFO itself left out)."""
    calls = {k.removeprefix("cmdstat_"): after[k] - before.get(k, 0) for k in after}
    return {k: v for k, v in calls.items() if v and k != "info"}


def run(tiles: int, workers: int, pixel_bytes: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp, RedisServer(Path(tmp)) as srv:
        q = Queue.from_url(srv.url)
        q.put_scene("bench", "{}", {})
        q.create_job("bench", tiles, 1, 1)  # tiles 1x1 pixel: the work is all coordination
        r = srv.client()
        before, cpu0 = commandstats(r), redis_cpu_s(r)
        out = mp.Queue()
        procs = [mp.Process(target=_consume, args=(srv.url, f"w{i}", pixel_bytes, out))
                 for i in range(workers)]  # fmt: skip
        t0 = time.perf_counter()
        for p in procs:
            p.start()
        results = [out.get() for _ in procs]
        wall = time.perf_counter() - t0
        for p in procs:
            p.join()
        calls = calls_between(before, commandstats(r))
        redis_cpu = redis_cpu_s(r) - cpu0
        done = sum(n for n, _ in results)
        per_worker_s = max(s for _, s in results)
        assert done == tiles, (done, tiles)
        return {
            "tiles": tiles,
            "workers": workers,
            "pixel_bytes": pixel_bytes,
            "tiles_per_s": tiles / wall,
            "coordination_ms_per_tile": 1000.0 * per_worker_s * workers / tiles,
            "redis_calls_per_tile": sum(calls.values()) / tiles,
            "redis_calls": {k: round(v / tiles, 2) for k, v in sorted(calls.items())},
            "redis_cpu_ms_per_tile": 1000.0 * redis_cpu / tiles,
            "max_tiles_per_s_one_redis": tiles / redis_cpu if redis_cpu else float("inf"),
        }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--tiles", type=int, default=3000)
    ap.add_argument(
        "--tile-seconds", type=float, default=1.0,
        help="a real tile's render time, to turn Redis capacity into workers",
    )  # fmt: skip
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    rows = []
    for workers, pixel_bytes in ((1, 0), (1, 64 * 64 * 12), (2, 64 * 64 * 12)):
        rows.append(run(args.tiles, workers, pixel_bytes))
    print(
        f"{'workers':>7} {'payload':>8} {'tiles/s':>8} {'coord ms/tile':>13} {'cmds/tile':>9} "
        f"{'redis cpu ms/tile':>17} {'max tiles/s':>11} {'workers fed':>11}"
    )
    for row in rows:
        fed = row["max_tiles_per_s_one_redis"] * args.tile_seconds
        print(f"{row['workers']:>7} {row['pixel_bytes']:>8} {row['tiles_per_s']:>8.0f} "
              f"{row['coordination_ms_per_tile']:>13.2f} {row['redis_calls_per_tile']:>9.1f} "
              f"{row['redis_cpu_ms_per_tile']:>17.3f} {row['max_tiles_per_s_one_redis']:>11.0f} "
              f"{fed:>11.0f}")  # fmt: skip
    print(f"(workers fed: one Redis core's tiles/s x {args.tile_seconds:g} s per tile)")
    print("commands per tile:", json.dumps(rows[-1]["redis_calls"]))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
