"""Tiles scheduled by cost, and the ETA, on a scene whose cost varies strongly from top to bottom.

One run, side by side, alternating: the same job on a local farm (bench/local_farm.py: a private
Redis, the API, N worker processes) in row order with the tile-count ETA (the farm before issue
15: RAYFARM_PROBE_TILES above the job's tiles), and with the cost probe (tiles longest first, the
ETA from their costs). Per run:

- makespan: the job's started_at to its last tile's commit (the events' stream ids);
- ideal: total tile seconds / workers + the longest tile (the task view's seconds), and the
  ratio makespan / ideal (issue 15's target: <= 1.05);
- the ETA's error at 25 % and 50 % progress: polling GET /jobs/{id} every 0.1 s, the first
  answer with progress >= p, (eta_s - the time that was actually left) / the time actually left.

    python bench/schedule.py                      # 640x480, 300 tiles of 32, 2 workers, 3 rounds
    python bench/schedule.py --rounds 1 --width 320 --height 240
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

sys.path.insert(0, str(Path(__file__).resolve().parent))
from farm_bench import iso  # noqa: E402
from local_farm import ROOT, local_farm  # noqa: E402

sys.path.insert(0, str(ROOT))
from worker.queue import Queue  # noqa: E402


def gradient_scene(width: int, height: int, spp: int) -> dict:
    """Sky at the top, then rows of mirror and glass spheres, ever more of them towards the bottom,
    over a mirror checker floor: a row of tiles at the bottom costs 10x or more one at the top."""
    objects = []
    for row in range(6):
        y = -0.2 - 0.45 * row
        n = 2 + 3 * row
        for k in range(n):
            x = -3.0 + 6.0 * (k + 0.5) / n
            mat = "glass" if (row + k) % 3 == 0 else "mirror"
            objects.append({"type": "sphere", "center": [x, y, -row * 0.3],
                            "radius": 0.2 + 0.02 * row, "material": mat})  # fmt: skip
    objects.append({"type": "plane", "point": [0, -2.9, 0], "normal": [0, 1, 0],
                    "material": "floor"})  # fmt: skip
    return {
        "format": "rayfarm/scene@1",
        "camera": {"eye": [0, 0.2, 7], "look_at": [0, -1.2, 0], "up": [0, 1, 0], "fov_y_deg": 50},
        "image": {"width": width, "height": height, "spp": spp, "max_depth": 5, "seed": 0},
        "background": [0.2, 0.3, 0.5],
        "ambient": [0.1, 0.1, 0.1],
        "lights": [{"type": "point", "position": [4, 6, 6], "color": [0.7, 0.7, 0.7]},
                   {"type": "point", "position": [-5, 4, 3], "color": [0.4, 0.4, 0.4]},
                   {"type": "point", "position": [0, 8, -4], "color": [0.3, 0.3, 0.3]}],
        "materials": {
            "mirror": {"color": [0.9, 0.9, 0.9], "kd": 0.2, "ks": 0.6, "shininess": 60,
                       "kr": 0.7},
            "glass": {"color": [1, 1, 1], "kd": 0.05, "ks": 0.5, "shininess": 100, "kt": 0.8,
                      "kr": 0.2, "ior": 1.5},
            "floor": {"color": [0.8, 0.8, 0.8], "kd": 0.6, "ks": 0.2, "shininess": 20, "kr": 0.4,
                      "checker": {"color": [0.2, 0.2, 0.2], "size": 0.5}},
        },
        "objects": objects,
    }  # fmt: skip


def one_run(doc: dict, tile: int, workers: int, probe: bool, data: Path) -> dict:
    os.environ["RAYFARM_PROBE_TILES"] = "2" if probe else str(1 << 30)
    with local_farm(data, workers) as (srv, base, auth):
        r = httpx.post(f"{base}/jobs", params={"tile_size": tile}, json=doc, headers=auth,
                       timeout=60)  # fmt: skip
        r.raise_for_status()
        job = r.json()["id"]
        polls = []
        while True:
            rec = httpx.get(f"{base}/jobs/{job}", headers=auth, timeout=10).json()
            polls.append((time.time(), rec["progress"], rec["eta_s"], rec["tiles_done"]))
            if rec["status"] in ("done", "failed", "cancelled"):
                break
            time.sleep(0.1)
        detail = httpx.get(f"{base}/jobs/{job}/tiles", params={"detail": "true"}, headers=auth,
                           timeout=30).json()  # fmt: skip
        seconds = [t["seconds"] for t in detail["tiles"]]
        q = Queue(srv.client())
        ev, last_id = [], "0-0"
        while batch := q.events(job, last_id, block_ms=10):  # 500 a read: every one
            ev += batch
            last_id = batch[-1][0]
        tiles_from = q.job(job)["pass_started_at"]  # the probe's end (0: no probe)
        last = max(int(i.split("-")[0]) / 1000 for i, f in ev if f.get("type") == "tile")
    started = iso(rec["started_at"])
    makespan = last - started
    ideal = sum(seconds) / workers + max(seconds)
    out = {"probe": probe, "status": rec["status"], "tiles": len(seconds),
           "makespan_s": makespan, "ideal_s": ideal, "ratio": makespan / ideal,
           "tile_s_min": min(seconds), "tile_s_max": max(seconds),
           "job_s": iso(rec["finished_at"]) - iso(rec["created_at"]),
           "probe_s": tiles_from - started if tiles_from else 0.0,
           "first_tile_s": min(int(i.split("-")[0]) / 1000 for i, f in ev
                               if f.get("type") == "tile") - started}  # fmt: skip
    for p in (0.25, 0.5):
        t, _, eta, done = next((x for x in polls if x[1] >= p and x[2] is not None), polls[-1])
        left = last - t
        ok = eta is not None and left > 0
        out[f"eta_err_{int(p * 100)}"] = (eta - left) / left if ok else None
        # the tile-count ETA from the same answer (the formula before issue 15), side by side
        total = len(seconds)
        count_eta = (total - done) * (t - started) / done if done else None
        out[f"count_eta_err_{int(p * 100)}"] = (count_eta - left) / left if count_eta else None
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--spp", type=int, default=4)
    ap.add_argument("--tile", type=int, default=32)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args(argv)
    doc = gradient_scene(args.width, args.height, args.spp)
    runs = []
    with tempfile.TemporaryDirectory(prefix="rayfarm-sched-") as tmp:
        for k in range(args.rounds):
            for probe in (False, True):
                res = one_run(doc, args.tile, args.workers, probe, Path(tmp) / f"{k}-{probe}")
                res["load"] = os.getloadavg()[0]
                runs.append(res)
                print(json.dumps(res), flush=True)
    print(f"\n{'schedule':<22}{'makespan':>9}{'ideal':>8}{'ratio':>7}{'eta@25%':>9}{'eta@50%':>9}"
          f"{'tile s min-max':>16}")  # fmt: skip
    for r in runs:
        name = "cost probe, LPT" if r["probe"] else "row order"
        e25 = r["eta_err_25"] if r["probe"] else r["count_eta_err_25"]
        e50 = r["eta_err_50"] if r["probe"] else r["count_eta_err_50"]
        fmt = lambda e: f"{e:+.0%}" if e is not None else "-"  # noqa: E731
        print(
            f"{name:<22}{r['makespan_s']:>9.2f}{r['ideal_s']:>8.2f}{r['ratio']:>7.3f}"
            f"{fmt(e25):>9}{fmt(e50):>9}{r['tile_s_min']:>8.3f}-{r['tile_s_max']:.3f}"
        )
    results = ROOT / "bench" / "results"
    results.mkdir(exist_ok=True)
    (results / "schedule.json").write_text(json.dumps(runs, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
