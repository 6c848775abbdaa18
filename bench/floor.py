"""The Embree floor: rayfarm's logical rays replayed through one plain Embree scene, no shading.

In this one process: build the World of the seeds workload, render it tile by tile (64x64, timed),
and after each tile render it again (untimed) with `world.hits.record = []`, which records every
query's rays (the rays the tracer asked about; while recording, the depth loop and shading run
their numpy path, so the shadow rays the kernel's fused shading would cast from C are recorded
too; the timed render runs the kernel's depth loop, tracer/native/trace.c), then replay them
through a single embreex triangle scene (`rtcore_scene.EmbreeScene` + `TriangleMesh`) built
from `world.prims` by bench/hull_mesh.py: the exact triangles, an 80-face icosphere around each
sphere, a 6-sided capped prism around each cone, a bounding rectangle for each non-convex
polygon. One Embree call per batch of logical rays, each ray once: `run(o, d, output=1)` for
closest-hit rays, `run(o, d, dists=tmax, query="OCCLUDED")` for shadow rays. Only those calls
are timed; the first render of each tile is timed separately in the same loop (neither the
recording nor the replay is in it).

    python bench/floor.py                  # 640x512, spp 10 (a quarter of the workload's pixels)
    python bench/floor.py --full           # 1280x1024, spp 10 (the workload itself)
    python bench/floor.py --width 320 --height 256 --spp 2

The floor is what a renderer built on this Embree binding would pay for intersection alone,
with its analytic primitives as triangle hulls and perfect culling: no exact analytic tests, no
shading, no numpy bookkeeping. It is a cost yardstick, not a tight bound nor a correct
renderer: a closest-hit ray asks for the first *triangle*, hull faces included, which is
roughly what a hull-based tracer must find first; the compiled kernel the tracer runs has no
hulls (its spheres, cones and polygons are Embree user geometry, tested exactly in float64), so
it does different work for the same rays. Analytic planes are not in the floor scene (the
kernel tests them in C before Embree).
"""

from __future__ import annotations

import argparse
import copy
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh
from hull_mesh import floor_mesh

from tracer.loading import load_scene
from tracer.render import render_tile
from tracer.tiles import tile_grid
from tracer.whitted import new_stats
from tracer.world import World

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
RESULTS = BENCH / "results"

TILE = 64
DEFAULT_SIZE = (640, 512, 10)
FULL_SIZE = (1280, 1024, 10)
F32_MAX = float(np.finfo(np.float32).max)


def floor_scene(world: World) -> tuple[Any, Any, dict[str, int]]:
    """One plain embreex scene of the World's exact triangles and its primitives' hulls, its
    mesh (keep a reference while the scene is used) and the face count of each part."""
    verts, faces, counts = floor_mesh(world.prims)
    scene = rtcore_scene.EmbreeScene()
    mesh = TriangleMesh(scene, verts, faces) if len(faces) else None
    return scene, mesh, counts


# --- the measurement ----------------------------------------------------------------------------
def measure_floor(scene: Any, tile: int = TILE) -> dict[str, Any]:
    """Render a loaded tracer Scene tile by tile, replaying each tile's rays; the numbers."""
    t0 = time.perf_counter()
    world = World(scene)
    build_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    floor, _mesh, faces = floor_scene(world)
    floor_build_s = time.perf_counter() - t0
    hits = world.hits
    hits.counters.__init__()
    stats = new_stats()
    render_s = floor_s = closest_s = occluded_s = 0.0
    n_closest = n_occluded = closest_hits = occluded_hits = 0
    try:
        for rect in tile_grid(world.width, world.height, tile):
            t0 = time.perf_counter()
            render_tile(world, rect, stats)
            render_s += time.perf_counter() - t0
            # the same tile again, untimed, recording its rays (recording copies every batch,
            # and the depth loop takes its numpy path to expose the shadow rays); counters dropped
            counted = copy.copy(hits.counters)
            hits.record = []
            render_tile(world, rect, new_stats())
            hits.counters = counted
            for kind, o, d, tmax in hits.record:
                if len(o) == 0:
                    continue
                if kind == "closest":
                    t0 = time.perf_counter()
                    res = floor.run(o, d, output=1)
                    dt = time.perf_counter() - t0
                    closest_s += dt
                    n_closest += len(o)
                    closest_hits += int(np.count_nonzero(res["primID"] >= 0))
                else:
                    tm = np.minimum(tmax, F32_MAX).astype(np.float32)
                    t0 = time.perf_counter()
                    res = floor.run(o, d, dists=tm, query="OCCLUDED")
                    dt = time.perf_counter() - t0
                    occluded_s += dt
                    n_occluded += len(o)
                    occluded_hits += int(np.count_nonzero(res >= 0))
                floor_s += dt
            hits.record = None  # the next tile's timed render records nothing
    finally:
        hits.record = None
    c = hits.counters
    logical = n_closest + n_occluded
    return {
        "width": world.width,
        "height": world.height,
        "spp": world.spp,
        "max_depth": world.max_depth,
        "tile": tile,
        "faces": faces,
        "build_s": build_s,
        "floor_build_s": floor_build_s,
        "rays_closest": n_closest,
        "rays_occluded": n_occluded,
        "rays_total": logical,
        "closest_hit_fraction": closest_hits / max(n_closest, 1),
        "occluded_fraction": occluded_hits / max(n_occluded, 1),
        "floor_s": floor_s,
        "floor_closest_s": closest_s,
        "floor_occluded_s": occluded_s,
        "wall_s": floor_s,  # what bench/run.py's table reads
        "render_s": render_s,
        "ratio": render_s / floor_s if floor_s > 0 else None,
        "embree_s": c.embree_s,
        "embree_rays": c.embree_rays,
        "prim_tests": c.prim_tests,
        "outside_kernel_share": 1.0 - c.embree_s / render_s if render_s > 0 else None,
        "tracer_stats": stats,
        "hits_stage": type(hits).__name__,
    }


def embree_floor(scene_path: str | Path, width: int, height: int, spp: int) -> dict[str, Any]:
    """measure_floor on the scene file at path, at width x height, spp."""
    scene = load_scene(scene_path).with_image(width=width, height=height, spp=spp)
    return measure_floor(scene)


def print_floor(r: dict[str, Any]) -> None:
    """The Embree-floor table."""
    st = r["tracer_stats"]
    check = (
        "yes"
        if r["rays_closest"] == st["eye"] + st["reflected"] + st["refracted"]
        and r["rays_occluded"] == st["shadow"]
        else "NO"
    )
    faces = ", ".join(f"{k} {v:,}" for k, v in r["faces"].items())
    print(
        f"\nEmbree floor: seeds workload at {r['width']}x{r['height']}, spp {r['spp']}, "
        f"depth {r['max_depth']}, one process, {r['tile']}x{r['tile']} tiles"
    )
    print(f"  floor scene: {faces} triangles, built in {r['floor_build_s']:.2f} s")
    print(f"  World build {r['build_s']:.2f} s (hits stage: {r['hits_stage']})")
    rows = [
        ("logical rays, closest", f"{r['rays_closest']:,}"),
        ("logical rays, occluded", f"{r['rays_occluded']:,}"),
        ("  (= tracer's eye+refl+refr, shadow)", check),
        ("  closest rays hitting a triangle", f"{r['closest_hit_fraction']:.1%}"),
        ("  shadow rays blocked by a triangle", f"{r['occluded_fraction']:.1%}"),
        ("Embree floor (s)", f"{r['floor_s']:.2f}"),
        ("  closest / occluded (s)", f"{r['floor_closest_s']:.2f} / {r['floor_occluded_s']:.2f}"),
        ("  floor Mrays/s", f"{r['rays_total'] / r['floor_s'] / 1e6:.2f}"),
        ("rayfarm render, 1 process (s)", f"{r['render_s']:.2f}"),
        ("  rayfarm Mrays/s", f"{r['rays_total'] / r['render_s'] / 1e6:.2f}"),
        ("ratio rayfarm / floor (target <= 3)", f"{r['ratio']:.2f}"),
        ("kernel's own time, the depth loop's calls (s)", f"{r['embree_s']:.2f}"),
        ("  kernel / floor", f"{r['embree_s'] / r['floor_s']:.2f}"),
        ("kernel rays (embree_rays)", f"{r['embree_rays']:,}"),
        ("  embree_rays / logical ray", f"{r['embree_rays'] / r['rays_total']:.2f}"),
        ("exact primitive tests / logical ray", f"{r['prim_tests'] / r['rays_total']:.2f}"),
        ("share outside the kernel, 1 - kernel/render", f"{r['outside_kernel_share']:.1%}"),
    ]
    for name, val in rows:
        print(f"  {name:46}{val:>16}")


def main(argv: list[str] | None = None) -> int:
    from measure import save_results
    from seeds_scene import write_scene

    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--width", type=int, default=DEFAULT_SIZE[0])
    ap.add_argument("--height", type=int, default=DEFAULT_SIZE[1])
    ap.add_argument("--spp", type=int, default=DEFAULT_SIZE[2])
    ap.add_argument("--full", action="store_true", help="the workload's own 1280x1024, spp 10")
    ap.add_argument("--work-dir", type=Path, default=ROOT / "out" / "bench")
    ap.add_argument("--json", type=Path, default=RESULTS / "floor.json")
    args = ap.parse_args(argv)
    w, h, spp = FULL_SIZE if args.full else (args.width, args.height, args.spp)
    scene = write_scene(args.work_dir / "seeds_floor.json", width=w, height=h, spp=spp)
    print(f"Embree floor: {w}x{h}, spp {spp}, one process ...", flush=True)
    res = embree_floor(scene, w, h, spp)
    print_floor(res)
    save_results(args.json, res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
