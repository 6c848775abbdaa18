"""Hull options: how finely to tessellate the Embree hulls around spheres (the numpy hits stage).

tracer/geometry/proxies.py's SPHERE_SUBDIVISIONS (read when a World is built) sets the icosphere
level of every sphere's hull: 0 -> 20 faces, 1 -> 80 (the default), 2 -> 320. A finer hull hugs
its sphere more tightly (fewer Embree hits that lead to a wasted exact test and a restart) but
gives Embree more faces to build and traverse. For each scene and level this script builds the
World and renders the image in this one process, 64x64 tiles, and reports the World build time,
the render time, Embree rays (hull restarts included) and exact hull tests per logical ray. The
hulls only cull, so the image must not change: the table prints the largest difference from the
default level's image.

Scenes: SPD's sphereflake (bench/sphereflake.py; depth 4 = 7,381 spheres, like balls_s4.nff) and
the seeds workload (600 spheres, 400 triangles), both at 512x512, spp 1 by default.

    python bench/hulls.py
    python bench/hulls.py --depth 3 --size 256 --levels 0 1
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from floor import count_upfront, kernel_env, neighbour_stats

from tracer.geometry import proxies
from tracer.loading import load_scene
from tracer.render import render_tile
from tracer.tiles import tile_grid
from tracer.whitted import new_stats
from tracer.world import World

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
RESULTS = BENCH / "results"
LEVELS = (0, 1, 2)
DEFAULT_LEVEL = 1
TILE = 64


def icosphere_faces(level: int) -> int:
    """Faces of an icosphere of this subdivision level."""
    return 20 * 4**level


def measure_level(scene: Any, level: int, tile: int = TILE) -> tuple[dict[str, Any], np.ndarray]:
    """Build and render `scene` with SPHERE_SUBDIVISIONS = level; (numbers, image). Hulls are
    the numpy hits stage's, so the World is built with RAYFARM_KERNEL=numpy."""
    saved = proxies.SPHERE_SUBDIVISIONS
    proxies.SPHERE_SUBDIVISIONS = level
    try:
        with kernel_env("numpy"):
            t0 = time.perf_counter()
            world = World(scene)
            build_s = time.perf_counter() - t0
    finally:
        proxies.SPHERE_SUBDIVISIONS = saved
    geo = world.geometry
    geo.counters.__init__()
    upfront = count_upfront(geo)
    stats = new_stats()
    img = np.empty((world.height, world.width, 3), dtype=np.float32)
    render_s = 0.0
    for t in tile_grid(world.width, world.height, tile):
        t0 = time.perf_counter()
        img[t.y0 : t.y1, t.x0 : t.x1] = render_tile(world, t, stats)
        render_s += time.perf_counter() - t0
    c = geo.counters
    # One closest query per eye/reflected/refracted ray, one occlusion query per shadow ray
    # (bench/floor.py checks this against the rays the tracer records).
    logical = stats["eye"] + stats["reflected"] + stats["refracted"] + stats["shadow"]
    embree = getattr(geo, "embree", None)
    return {
        "level": level,
        "hull_faces": icosphere_faces(level),
        "embree_faces": getattr(embree, "n_faces", None),
        "build_s": build_s,
        "render_s": render_s,
        "logical_rays": logical,
        "embree_rays": c.embree_rays,
        "embree_s": c.embree_s,
        "hull_tests": c.hull_tests,
        "hull_step_limit": c.hull_step_limit,
        "upfront_pairs": upfront[0],
        "neighbours_mean_max": neighbour_stats(geo),
        "upfront_per_ray": upfront[0] / max(logical, 1),
        "embree_rays_per_ray": c.embree_rays / max(logical, 1),
        "hull_tests_per_ray": c.hull_tests / max(logical, 1),
    }, img


def measure_scene(name: str, scene: Any, levels: tuple[int, ...]) -> dict[str, Any]:
    """measure_level for every level, plus each image's max abs difference from the reference
    level's (DEFAULT_LEVEL if measured, else the first)."""
    rows, images = [], {}
    for level in levels:
        print(f"  {name}: SPHERE_SUBDIVISIONS = {level} ...", flush=True)
        row, images[level] = measure_level(scene, level)
        rows.append(row)
    ref = DEFAULT_LEVEL if DEFAULT_LEVEL in images else levels[0]
    for row in rows:
        diff = np.abs(images[row["level"]] - images[ref])
        row["max_abs_diff"] = float(diff.max())
        row["pixels_differing"] = int(np.count_nonzero(diff.max(axis=2)))
        row["reference_level"] = ref
    img = scene.image
    return {
        "scene": name,
        "width": img.width,
        "height": img.height,
        "spp": img.spp,
        "max_depth": img.max_depth,
        "spheres": sum(o.type == "sphere" for o in scene.objects),
        "rows": rows,
    }


def _nbrs(mm: tuple[float, int] | None) -> str:
    return "n/a" if mm is None else f"{mm[0]:.1f}/{mm[1]:,}"


def print_hulls(res: dict[str, Any]) -> None:
    """One table per scene."""
    head = (
        f"{'subdiv':>6}{'faces':>6}{'build s':>9}{'render s':>10}{'embree s':>10}"
        f"{'logical rays':>14}{'embree/ray':>12}{'tests/ray':>11}{'upfront/ray':>13}"
        f"{'nbrs mean/max':>15}{'max |d|':>9}"
    )
    for s in res["scenes"]:
        print(
            f"\nhull options: {s['scene']} ({s['spheres']:,} spheres), {s['width']}x{s['height']},"
            f" spp {s['spp']}, depth {s['max_depth']}, one process"
        )
        print(head)
        for r in s["rows"]:
            print(
                f"{r['level']:>6}{r['hull_faces']:>6}{r['build_s']:>9.2f}{r['render_s']:>10.2f}"
                f"{r['embree_s']:>10.2f}{r['logical_rays']:>14,}{r['embree_rays_per_ray']:>12.2f}"
                f"{r['hull_tests_per_ray']:>11.2f}{r['upfront_per_ray']:>13.2f}"
                f"{_nbrs(r['neighbours_mean_max']):>15}{r['max_abs_diff']:>9.2g}"
            )
        bad = [r for r in s["rows"] if r["max_abs_diff"] > 0]
        ref = s["rows"][0]["reference_level"]
        if bad:
            print(
                "  images differ from level "
                f"{ref}'s: "
                + ", ".join(f"level {r['level']}: {r['pixels_differing']} px" for r in bad)
            )
        else:
            print(f"  images identical across levels (max abs difference 0 vs level {ref})")
        if any(r["hull_step_limit"] for r in s["rows"]):
            print("  warning: some rays hit MAX_HULL_STEPS")


def run_hulls(
    depth: int = 4, size: int = 512, spp: int = 1, levels: tuple[int, ...] = LEVELS
) -> dict[str, Any]:
    """The hull-options measurements for the sphereflake and the seeds workload."""
    from seeds_scene import seeds_scene
    from sphereflake import check_nff, sphereflake_scene

    flake = load_scene(sphereflake_scene(depth=depth, width=size, height=size, spp=spp))
    seeds = load_scene(seeds_scene(width=size, height=size, spp=spp))
    nff = check_nff(depth) if depth == 4 else None
    return {
        "levels": list(levels),
        "sphereflake_vs_balls_s4_nff": nff,
        "scenes": [
            measure_scene(f"sphereflake depth {depth}", flake, levels),
            measure_scene("seeds workload", seeds, levels),
        ],
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--depth", type=int, default=4, help="sphereflake levels (4: 7,381 spheres)")
    ap.add_argument("--size", type=int, default=512, help="square image side, both scenes")
    ap.add_argument("--spp", type=int, default=1)
    ap.add_argument("--levels", type=int, nargs="+", default=list(LEVELS))
    ap.add_argument("--json", type=Path, default=RESULTS / "hulls.json")
    args = ap.parse_args(argv)
    res = run_hulls(args.depth, args.size, args.spp, tuple(args.levels))
    print_hulls(res)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(res, indent=2) + "\n")
    print(f"\nresults: {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
