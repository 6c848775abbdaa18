"""The farm against `rayfarm render` on the same scene, in one run: the farm's throughput as a
share of local throughput (target >= 90 % at 64x64 tiles), and the images compared bit for bit.

The farm is real: a private Redis, the API under uvicorn, N worker processes; the scene goes in
through POST /api/v1/jobs and the image comes back through GET .../image. Workers are started
before the clock starts (a farm's workers are running when a job arrives); each builds the
scene's BVH on its first tile, as each `rayfarm render` process does.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from local_farm import RAYFARM, local_farm  # noqa: E402
from seeds_scene import seeds_scene  # noqa: E402

from tracer.imageio import read_image  # noqa: E402
from worker.queue import Queue  # noqa: E402


def iso(stamp: str) -> float:
    from datetime import datetime

    return datetime.fromisoformat(stamp.replace("Z", "+00:00")).timestamp()


def rec_start(rec: dict) -> float:
    return iso(rec["started_at"])


def local_render(scene: Path, out: Path, workers: int, tile: int) -> float:
    t0 = time.perf_counter()
    subprocess.run([*RAYFARM, "render", str(scene), "-o", str(out), "--workers", str(workers),
                    "--tile-size", str(tile), "--quiet"], check=True)  # fmt: skip
    return time.perf_counter() - t0


def farm_render(scene: Path, out: Path, workers: int, tile: int, data: Path) -> dict:
    with local_farm(data, workers) as (srv, base, auth):
        t0 = time.perf_counter()
        t_submit = time.time()
        r = httpx.post(f"{base}/jobs", params={"tile_size": tile},
                       content=scene.read_bytes(),
                       headers={"content-type": "application/json"} | auth,
                       timeout=60)  # fmt: skip
        r.raise_for_status()
        job = r.json()["id"]
        status = lambda: httpx.get(f"{base}/jobs/{job}", headers=auth, timeout=10).json()  # noqa: E731
        while (rec := status())["status"] not in (
            "done",
            "failed",
            "cancelled",
        ):
            time.sleep(0.25)  # gentle: the API shares the cores with the workers
        wall = time.perf_counter() - t0  # as this script's 4 Hz polling saw it
        img = httpx.get(
            f"{base}/jobs/{job}/image", params={"format": "exr"}, headers=auth, timeout=60
        )
        out.write_bytes(img.content)
        ev = Queue(srv.client()).events(job, "0-0", block_ms=10)
        tiles_t = [int(i.split("-")[0]) / 1000 for i, f in ev if f.get("type") == "tile"]
        phases = {
            "start_latency_s": rec_start(rec) - t_submit,
            "render_span_s": (max(tiles_t) - min(tiles_t)) if tiles_t else 0.0,
            "assembly_s": iso(rec["finished_at"]) - max(tiles_t) if tiles_t else 0.0,
        }
        stats = srv.client().info("commandstats")
        calls = sum(int(v["calls"]) for v in stats.values())
        return {
            "wall_s": wall,
            # submit to the job's finished_at (the server's clock, this machine's): without
            # the up-to-0.25 s the polling above adds
            "done_s": iso(rec["finished_at"]) - t_submit,
            "status": rec["status"],
            "tiles": rec["tiles_total"],
            "worker_seconds": rec["stats"]["worker_seconds"],
            "redis_calls": calls,
            **phases,
        }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--width", type=int, default=1280)
    ap.add_argument("--height", type=int, default=1024)
    ap.add_argument("--spp", type=int, default=10)
    ap.add_argument("--tile", type=int, default=64)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--json", default=str(ROOT / "bench" / "results" / "farm.json"))
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        scene = tmp / "seeds.json"
        scene.write_text(json.dumps(seeds_scene(args.width, args.height, args.spp)))
        local_s = local_render(scene, tmp / "local.exr", args.workers, args.tile)
        farm = farm_render(scene, tmp / "farm.exr", args.workers, args.tile, tmp / "farm")
        a, meta = read_image(tmp / "local.exr")
        b, _ = read_image(tmp / "farm.exr")
        identical = bool(np.array_equal(a, b))
    share = local_s / farm["done_s"]
    local_ws = float(meta.get("rayfarm:worker_seconds", 0.0))
    print(f"seeds workload {args.width}x{args.height} spp {args.spp}, {args.tile}x{args.tile} "
          f"tiles ({farm['tiles']}), {args.workers} workers")  # fmt: skip
    print(f"  rayfarm render (local)          {local_s:8.2f} s")
    print(f"  through the farm (submit→done)  {farm['done_s']:8.2f} s   (seen by 4 Hz polling: "
          f"{farm['wall_s']:.2f} s)")  # fmt: skip
    print(f"  farm throughput / local         {share:8.1%}   (target >= 90%)")
    print(f"  tile render seconds, summed     {farm['worker_seconds']:8.2f} s   (local: "
          f"{local_ws:.2f} s)")  # fmt: skip
    print(f"  Redis commands per tile         {farm['redis_calls'] / farm['tiles']:8.1f}")
    print(f"  submit -> first tile taken      {farm['start_latency_s']:8.2f} s")
    print(f"  first -> last tile committed    {farm['render_span_s']:8.2f} s")
    print(f"  last tile -> job done (assembly){farm['assembly_s']:8.2f} s")
    print(f"  images bit-identical            {identical}")
    res = {**vars(args), "local_s": local_s, "local_worker_seconds": local_ws,
           **{f"farm_{k}": v for k, v in farm.items()}, "share": share,
           "identical": identical}  # fmt: skip
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(res, indent=2))
    return 0 if identical else 1


if __name__ == "__main__":
    sys.exit(main())
