"""`rayfarm worker --procs N` (N render threads sharing one World) against N worker processes
(a World each), side by side on one machine: a job's wall time from the first tile taken to the
last committed, and the workers' peak memory (VmHWM summed over their processes).

    python bench/worker_threads.py [--scene S ...] [--runs 3] [--n 2]

Each run: a private Redis, a job of the scene at --size, workers started, timed until every tile
is committed (the World's build included: a farm worker builds it on its first tile).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tracer.identity import canonical_json, scene_hash  # noqa: E402
from tracer.loading import load_scene  # noqa: E402
from worker.queue import Queue  # noqa: E402
from worker.redis_server import RedisServer  # noqa: E402

RAYFARM = [sys.executable, "-m", "service.cli", "worker"]
SHARED = ROOT.parent / "shared" / "scenes"


def peak_kib(pid: int) -> int:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def one_run(scene_path: Path, size: int, spp: int, tile: int, mode: str, n: int
            ) -> tuple[float, float]:  # fmt: skip
    scene = load_scene(scene_path)
    scene = scene.model_copy(update={"image": scene.image.model_copy(
        update={"width": size, "height": size, "spp": spp})})  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp, RedisServer(Path(tmp) / "redis") as srv:
        q = Queue.from_url(srv.url)
        digest = scene_hash(scene)
        q.put_scene(digest, canonical_json(scene).decode(), {})
        env = {**os.environ, "REDIS_URL": srv.url}
        args = [["--procs", str(n)]] if mode == "threads" else [[] for _ in range(n)]
        start = time.perf_counter()
        job = q.create_job(digest, size, size, tile, spp=scene.image.spp)
        procs = [subprocess.Popen([*RAYFARM, *a], env=env, stderr=subprocess.DEVNULL)
                 for a in args]  # fmt: skip
        peak = 0
        while len(q.committed_tiles(job)) < q.job(job)["tiles_total"]:
            peak = max(peak, sum(peak_kib(p.pid) for p in procs))
            time.sleep(0.05)
        wall = time.perf_counter() - start
        peak = max(peak, sum(peak_kib(p.pid) for p in procs))
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait(timeout=60)
        q.r.close()
        return wall, peak / 1024


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", action="append", help="NFF or scene document (mesh-free)")
    ap.add_argument("--size", type=int, default=384)
    ap.add_argument("--spp", type=int, default=1)
    ap.add_argument("--tile", type=int, default=32)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--n", type=int, default=2)
    ap.add_argument("--json", help="write the figures here")
    args = ap.parse_args(argv)
    scenes = [Path(s) for s in args.scene or [SHARED / "spd/nff/balls_s4.nff",
                                              SHARED / "spd/nff/tetra_s6.nff"]]  # fmt: skip
    results = {}
    for path in scenes:
        got: dict[str, list] = {"threads": [], "processes": []}
        for _ in range(args.runs):  # alternate, so that drifting load hits both alike
            for mode in ("threads", "processes"):
                got[mode].append(one_run(path, args.size, args.spp, args.tile, mode, args.n))
        row = {}
        for mode, runs in got.items():
            walls, peaks = [r[0] for r in runs], [r[1] for r in runs]
            row[mode] = {"wall_s": [min(walls), statistics.median(walls), max(walls)],
                         "peak_mib": statistics.median(peaks)}  # fmt: skip
        results[path.name] = row
        t, p = row["threads"], row["processes"]
        print(f"{path.name} {args.size}² spp {args.spp}: --procs {args.n}: "
              f"{t['wall_s'][1]:.2f} s, {t['peak_mib']:.0f} MiB;"
              f" {args.n} processes: {p['wall_s'][1]:.2f} s, {p['peak_mib']:.0f} MiB "
              f"(medians of {args.runs}; min/max {t['wall_s'][0]:.2f}/{t['wall_s'][2]:.2f} and "
              f"{p['wall_s'][0]:.2f}/{p['wall_s'][2]:.2f})", flush=True)  # fmt: skip
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
