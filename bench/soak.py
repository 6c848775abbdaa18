"""`make soak`: many jobs through a real farm, then all deleted: Redis must be back where it began.

A private Redis, the API (uvicorn, in this process) and N worker processes. The soak submits JOBS
jobs over HTTP from CLIENTS threads, each a small scene of its own (a different seed, so a
different scene hash and stored scene), every fifth one a zip with a mesh file; it waits for every
job to finish, downloads each image, deletes every job, lets the workers idle, and compares Redis
with the baseline taken before the first job:

- no key that names a job or a scene is left (rf:job:*, rf:scene:*, and the job ids in rf:jobs,
  rf:active, rf:assemble);
- the key count is the baseline's, give or take the farm-wide keys a run creates once (rf:stats,
  rf:events, rf:dead, rf:assemble:wake: bounded by their caps, not by the number of jobs);
- used_memory grows by at most MEMORY_SLACK over the baseline (the capped farm-wide streams and
  the allocator's own pages), however many jobs ran.

    python bench/soak.py                  # 300 jobs, 8 clients, 2 workers
    python bench/soak.py --jobs 50        # a quick one

Exit status 0 when Redis is back at its baseline, 1 otherwise (the report says what is left).
"""

from __future__ import annotations

import argparse
import io
import json
import sys
import tempfile
import time
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from local_farm import local_farm  # noqa: E402

from worker.queue import SCENE_GRACE_MS  # noqa: E402

MEMORY_SLACK = 8 << 20  # bytes: the capped farm-wide streams and allocator pages
ONCE = {"rf:stats", "rf:events", "rf:dead", "rf:assemble:wake", "rf:jobs", "rf:active",
        "rf:assemble", "rf:workers"}  # fmt: skip
OBJ = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"


def scene(k: int, mesh: bool) -> dict:
    objects = [{"type": "sphere", "center": [0, 0, 0], "radius": 1, "material": "m"}]
    if mesh:
        objects.append({"type": "mesh", "path": "tri.obj", "material": "m",
                        "transform": {"translate": [0.5, 0.5, 1.2]}})  # fmt: skip
    return {
        "format": "rayfarm/scene@1",
        "camera": {"eye": [0, 0, 4], "look_at": [0, 0, 0], "up": [0, 1, 0], "fov_y_deg": 40},
        "image": {"width": 48, "height": 32, "spp": 1, "max_depth": 2, "seed": k},
        "background": [0.1, 0.1, 0.2],
        "ambient": [0.1, 0.1, 0.1],
        "lights": [{"type": "point", "position": [3, 4, 5]}],
        "materials": {"m": {"color": [0.8, 0.3, 0.2], "kd": 0.7}},
        "objects": objects,
    }


def body(k: int) -> tuple[bytes, str]:
    mesh = k % 5 == 0
    doc = json.dumps(scene(k, mesh)).encode()
    if not mesh:
        return doc, "application/json"
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr("scene.json", doc)
        z.writestr("tri.obj", OBJ)
    return buf.getvalue(), "application/zip"


def snapshot(r) -> tuple[set[str], int]:
    keys = {k.decode() for k in r.scan_iter(count=1000)}
    return keys, int(r.info("memory")["used_memory"])


def run_job(base: str, auth: dict[str, str], k: int) -> str:
    data, ctype = body(k)
    with httpx.Client(base_url=base, headers=auth, timeout=60) as c:
        r = c.post("/jobs", content=data, headers={"content-type": ctype})
        r.raise_for_status()
        job = r.json()["id"]
        while (st := c.get(f"/jobs/{job}").json()["status"]) not in ("done", "failed", "cancelled"):
            time.sleep(0.2)
        if st != "done":
            raise RuntimeError(f"job {job} ended {st}")
        img = c.get(f"/jobs/{job}/image", params={"format": "png"})
        img.raise_for_status()
        return job


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--jobs", type=int, default=300)
    ap.add_argument("--clients", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    with (
        tempfile.TemporaryDirectory() as tmp,
        local_farm(Path(tmp), args.workers) as (srv, base, auth),
    ):
        r = srv.client()
        keys0, mem0 = snapshot(r)
        t0 = time.perf_counter()
        with ThreadPoolExecutor(args.clients) as pool:
            jobs = list(pool.map(lambda k: run_job(base, auth, k), range(args.jobs)))
        soak_s = time.perf_counter() - t0
        _, mem_peak = snapshot(r)
        with httpx.Client(base_url=base, headers=auth, timeout=60) as c:
            for job in jobs:
                res = c.delete(f"/jobs/{job}")
                if res.status_code not in (200, 204):
                    raise RuntimeError(f"DELETE {job}: {res.status_code} {res.text}")
        # a deleted job's scene expires SCENE_GRACE_MS after its last job goes (a submit of
        # the same scene meanwhile keeps it): wait for that, and the farm's next passes
        deadline = time.monotonic() + SCENE_GRACE_MS / 1000 + 30
        while time.monotonic() < deadline and any(r.scan_iter("rf:scene:*", count=1000)):
            time.sleep(1.0)
        time.sleep(2.0)
        keys1, mem1 = snapshot(r)
        left = sorted(k for k in keys1 - keys0 if k not in ONCE and not k.startswith("rf:worker"))
        named = sorted(k for k in keys1 if k.startswith(("rf:job:", "rf:scene:")))
        ids = [z for z in ("rf:jobs", "rf:active", "rf:assemble") if z in keys1 and
               (r.zcard(z) if r.type(z) == b"zset" else r.scard(z))]  # fmt: skip
        grew = mem1 - mem0
        print(f"{args.jobs} jobs from {args.clients} clients on {args.workers} workers in "
              f"{soak_s:.1f} s ({args.jobs / soak_s:.1f} jobs/s)")  # fmt: skip
        print(f"Redis keys: {len(keys0)} before, {len(keys1)} after; memory "
              f"{mem0 / 2**20:.1f} MiB before, {mem_peak / 2**20:.1f} at the peak, "
              f"{mem1 / 2**20:.1f} after ({grew / 2**20:+.2f} MiB)")  # fmt: skip
        ok = not left and not named and not ids and grew <= MEMORY_SLACK
        if not ok:
            print(f"NOT back at the baseline: {len(left)} new keys {left[:3]}, {len(named)} job or "
                  f"scene keys {named[:3]}, non-empty indexes {ids}, memory "
                  f"{grew / 2**20:+.2f} MiB (slack {MEMORY_SLACK / 2**20:.0f})")  # fmt: skip
        else:
            print("Redis is back at its baseline")
        return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
