"""Measure the render time of every tile of the seeds workload (bench/seeds_scene.py) in one
process with the compiled kernel, and save them as bench/data/seeds_tile_seconds.json: the
measured distribution bench/farm_sim.py draws its simulated tiles from.

    python bench/tile_times.py [--width 1280 --height 1024 --spp 10 --tile 64]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.seeds_scene import seeds_scene  # noqa: E402
from tracer.loading import load_scene  # noqa: E402
from tracer.render import render_tile  # noqa: E402
from tracer.tiles import tile_grid  # noqa: E402
from tracer.world import World  # noqa: E402

OUT = ROOT / "bench" / "data" / "seeds_tile_seconds.json"


def measure(width: int, height: int, spp: int, tile: int) -> dict:
    doc = json.dumps(seeds_scene(width, height, spp)).encode()
    t0 = time.perf_counter()
    world = World(load_scene(doc))
    build_s = time.perf_counter() - t0
    seconds = []
    for rect in tile_grid(width, height, tile):
        t = time.perf_counter()
        render_tile(world, rect)
        seconds.append(round(time.perf_counter() - t, 5))
    return {
        "what": f"seeds workload {width}x{height} spp {spp} depth 3, {tile}x{tile} tiles, "
        "render_tile seconds in tile order, one process, compiled kernel",
        "measured": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "load_average": round(os.getloadavg()[0], 2),
        "world_build_s": round(build_s, 4),
        "tile_size": tile,
        "seconds": seconds,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--width", type=int, default=1280)
    ap.add_argument("--height", type=int, default=1024)
    ap.add_argument("--spp", type=int, default=10)
    ap.add_argument("--tile", type=int, default=64)
    ap.add_argument("--out", default=str(OUT))
    args = ap.parse_args(argv)
    data = measure(args.width, args.height, args.spp, args.tile)
    s = sorted(data["seconds"])
    print(f"{len(s)} tiles: median {s[len(s) // 2] * 1000:.1f} ms, mean "
          f"{sum(s) / len(s) * 1000:.1f} ms, p90 {s[int(len(s) * 0.9)] * 1000:.1f} ms, max "
          f"{s[-1] * 1000:.1f} ms (load {data['load_average']})")  # fmt: skip
    Path(args.out).write_text(json.dumps(data, indent=None) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
