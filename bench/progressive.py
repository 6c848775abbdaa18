"""Time to the whole frame: a progressive job of the seeds workload against the same job plain.

One run, on a local farm (bench/local_farm.py: a private Redis, the API, N worker processes), the
seeds workload (bench/seeds_scene.py) with adaptive sampling up to 64 spp, submitted twice in
turn (after a warm-up job, alternating which goes first): with progressive=true and without.
Per run: the job's seconds from submission to done, and
for the progressive one the seconds to the end of each pass (the job's `pass` events) — the
whole frame is seen when pass 1 ends (issue 15's target: within 1/8 of the job's total time) —
and whether the two images are bit-identical (they must be).

    python bench/progressive.py                 # 640x512, 2 workers
    python bench/progressive.py --full          # 1280x1024
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from farm_bench import iso  # noqa: E402
from local_farm import ROOT, local_farm  # noqa: E402
from seeds_scene import seeds_scene  # noqa: E402

sys.path.insert(0, str(ROOT))
from tracer.imageio import read_image  # noqa: E402
from worker.queue import Queue  # noqa: E402


def run_job(base: str, auth: dict, srv, doc: dict, progressive: bool, out: Path) -> dict:
    params = {"progressive": "true"} if progressive else {}
    r = httpx.post(f"{base}/jobs", params=params, json=doc, headers=auth, timeout=120)
    r.raise_for_status()
    job = r.json()["id"]
    while (rec := httpx.get(f"{base}/jobs/{job}", headers=auth, timeout=10).json())["status"] \
            not in ("done", "failed", "cancelled"):  # fmt: skip
        time.sleep(0.25)
    img = httpx.get(f"{base}/jobs/{job}/image", params={"format": "exr"}, headers=auth,
                    timeout=120)  # fmt: skip
    out.write_bytes(img.content)
    created = iso(rec["created_at"])
    q, ev, last = Queue(srv.client()), [], "0-0"
    while batch := q.events(job, last, block_ms=10):  # 500 a read: every one, to the last
        ev += batch
        last = batch[-1][0]
    passes = [int(i.split("-")[0]) / 1000 - created for i, f in ev if f.get("type") == "pass"]
    return {"progressive": progressive, "status": rec["status"],
            "total_s": iso(rec["finished_at"]) - created, "pass_end_s": passes,
            "passes": rec["passes"], "rays": rec["stats"]["rays"],
            "tasks": sum(1 for _, f in ev if f.get("type") == "tile"),
            "worker_seconds": rec["stats"]["worker_seconds"]}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--full", action="store_true", help="1280x1024 (default 640x512)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--max-spp", type=int, default=64)
    ap.add_argument("--rounds", type=int, default=1)
    args = ap.parse_args(argv)
    w, h = (1280, 1024) if args.full else (640, 512)
    doc = seeds_scene(w, h, 1)
    doc["image"]["adaptive"] = {"max_spp": args.max_spp}
    runs = []
    with tempfile.TemporaryDirectory(prefix="rayfarm-prog-") as tmp:
        with local_farm(Path(tmp), args.workers) as (srv, base, auth):
            # a warm-up job: every worker's World of the scene built before anything is timed
            run_job(base, auth, srv, doc, False, Path(tmp) / "warm.exr")
            for k in range(args.rounds):
                pair = {}
                for progressive in (True, False) if k % 2 == 0 else (False, True):
                    res = run_job(base, auth, srv, doc, progressive,
                                  Path(tmp) / f"{k}-{progressive}.exr")  # fmt: skip
                    res["load"] = os.getloadavg()[0]
                    pair[progressive] = res
                    print(json.dumps(res), flush=True)
                same = np.array_equal(read_image(Path(tmp) / f"{k}-True.exr")[0],
                                      read_image(Path(tmp) / f"{k}-False.exr")[0])  # fmt: skip
                p, q = pair[True], pair[False]
                first = p["pass_end_s"][0] if p["pass_end_s"] else float("nan")
                print(
                    f"\n{w}x{h} adaptive up to {args.max_spp} spp, {args.workers} workers: "
                    f"pass 1 (the whole frame) after {first:.2f} s of {p['total_s']:.2f} s "
                    f"= {first / p['total_s']:.3f} of the job (target <= 0.125); passes end at "
                    + ", ".join(f"{t:.2f}" for t in p["pass_end_s"])
                    + f" s; plain job {q['total_s']:.2f} s (progressive / plain "
                    f"{p['total_s'] / q['total_s']:.3f}); images bit-identical: {same}"
                )
                runs.append({"progressive": p, "plain": q, "identical": same})
    results = ROOT / "bench" / "results"
    results.mkdir(exist_ok=True)
    (results / "progressive.json").write_text(json.dumps(runs, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
