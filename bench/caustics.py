"""Caustics' error against their time (issue 17): photon count and radius, bias against noise.

    python bench/caustics.py [--json bench/results/caustics.json]

The glass ball of tests/tracer/test_caustics.py (a ball of radius 0.5, ior 1.5, kt 0.9 on the
axis of a point light, its focus on the floor), whose caustic the test's 2-d brute force gives in
closed form (2 million meridional rays). At 40 floor points from the axis to ρ = 0.6 (the focus,
E ≈ 10, down to E ≈ 0.2) the map's estimate is compared with the true E(ρ) at the point: the
error splits into the disc's bias (the disc mean of the true E against E at the point: it grows
with the radius, and is largest in the focus) and the photons' noise (the estimate against that
disc mean: it falls with the photon count and with the radius). Relative errors, RMS over the
points. Times: the map's build (photon rays and all) and the estimate at 20k points (uniform
over the 2 × 2 square around the axis).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
for p in (ROOT, ROOT / "tests" / "tracer"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

from test_caustics import disc_mean, sphere_doc, sphere_profile  # noqa: E402

from tracer.loading import load_scene  # noqa: E402
from tracer.world import World  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", help="write the rows here")
    args = ap.parse_args()
    centres, values = sphere_profile()

    def true(q):
        return np.interp(np.hypot(q[:, 0], q[:, 2]), centres, values)

    rho = np.linspace(0.0, 0.6, 40)
    ang = np.arange(40) * 2.399963  # spread around the axis
    pts = np.stack([rho * np.cos(ang), np.zeros(40), rho * np.sin(ang)], 1)
    point = true(pts)
    rng = np.random.default_rng(1)
    many = np.stack([rng.uniform(-1, 1, 20_000), np.zeros(20_000),
                     rng.uniform(-1, 1, 20_000)], 1)  # fmt: skip
    rows = []
    print("| photons | radius | build | stored | map | estimate ×20k | bias | noise | total |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for radius in (0.01, 0.02, 0.05, 0.1):
        mean = disc_mean(true, pts, radius)
        bias = np.sqrt(((mean / point - 1) ** 2).mean())
        for photons in (25_000, 100_000, 400_000):
            t = time.perf_counter()
            world = World(load_scene(sphere_doc(photons, radius)))
            build = time.perf_counter() - t
            n = np.broadcast_to([0.0, 1.0, 0.0], pts.shape).copy()
            e = world.caustics_lookup.irradiance(world.to_local(pts), n)[:, 0]
            t = time.perf_counter()
            world.caustics_lookup.irradiance(
                world.to_local(many), np.broadcast_to([0.0, 1.0, 0.0], many.shape).copy()
            )
            look = time.perf_counter() - t
            noise = np.sqrt(((e / mean - 1) ** 2).mean())
            total = np.sqrt(((e / point - 1) ** 2).mean())
            size = len(world.photon_map.to_bytes())
            row = dict(
                photons=photons,
                radius=radius,
                build_s=build,
                stored=len(world.photon_map),
                bytes=size,
                lookup_s=look,
                bias=bias,
                noise=noise,
                total=total,
            )
            rows.append(row)
            print(f"| {photons:,} | {radius} | {build:.2f} s | {len(world.photon_map):,} | "
                  f"{size / 1e6:.1f} MB | {look:.2f} s | {bias:.4f} | {noise:.4f} | "
                  f"{total:.4f} |", flush=True)  # fmt: skip
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
