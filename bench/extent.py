"""Exact at any extent (issue 13): small objects beside a huge one, against the float64 oracle.

    python bench/extent.py [--width 96 --height 72] [--json bench/results/extent.json]

The scenes of tests/scenes.py `extent_scene` (six objects about 0.3 across on a planet of
radius R, inside a sky dome of radius R, the planet scene shrunk to 1e-4, and moved 3.7e6 from
the origin), each rendered by rayfarm (one process) and by tests/reference_tracer.py (float64,
one ray at a time, offsets that follow each hit). Prints, per case, the share of pixels whose
sRGB8 codes differ by at most 2 in every channel (the issue's figure) and by 0, and both
render times. The tests (tests/tracer/test_extent.py) hold the 2/255 share to >= 99.5 %.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
for p in (ROOT, ROOT / "tests"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

import reference_tracer  # noqa: E402

from scenes import extent_scene  # noqa: E402
from tracer.imageio import linear_to_srgb8  # noqa: E402
from tracer.loading import load_scene  # noqa: E402
from tracer.render import render_image  # noqa: E402
from tracer.world import World  # noqa: E402

CASES = [("planet", 1e3), ("planet", 1e5), ("planet", 1e7), ("dome", 1e4), ("dome", 1e6),
         ("tiny", 1e3), ("far", 1e4)]  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--width", type=int, default=96)
    ap.add_argument("--height", type=int, default=72)
    ap.add_argument("--json", type=Path, default=ROOT / "bench" / "results" / "extent.json")
    args = ap.parse_args(argv)
    rows = []
    print("| case | R | within 2/255 | identical codes | rayfarm s | reference s |")
    print("| --- | --- | --- | --- | --- | --- |")
    for case, radius in CASES:
        doc = extent_scene(case, radius, args.width, args.height)
        t0 = time.perf_counter()
        img = render_image(World(load_scene(doc)), tile_size=32)
        t1 = time.perf_counter()
        ref = reference_tracer.reference_render(doc)
        t2 = time.perf_counter()
        d = np.abs(linear_to_srgb8(img).astype(int) - linear_to_srgb8(ref).astype(int)).max(axis=2)
        row = dict(case=case, radius=radius, within2=float((d <= 2).mean()),
                   same=float((d == 0).mean()), rayfarm_s=t1 - t0, reference_s=t2 - t1)  # fmt: skip
        rows.append(row)
        print(f"| {case} | {radius:g} | {100 * row['within2']:.2f} % | {100 * row['same']:.2f} % "
              f"| {row['rayfarm_s']:.2f} | {row['reference_s']:.1f} |", flush=True)  # fmt: skip
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
