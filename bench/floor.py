"""The Embree floor: rayfarm's logical rays replayed through one plain Embree scene, no shading.

In this one process: build the World of the seeds workload, render it tile by tile (64x64), and
after each tile render it again with `world.geometry.record = []` (untimed) and replay the
recorded rays (the rays the tracer asked about) through a single embreex scene holding every
triangle the numpy hull walk's World gives Embree: the exact triangles and all the hull faces
(built with RAYFARM_KERNEL=numpy; the World that renders is whichever RAYFARM_KERNEL gives, the
native kernel by default, which has no hull faces but traces the same rays). One Embree call per
batch of logical rays, each ray once: `run(o, d, output=1)` for closest-hit rays, `run(o, d,
dists=tmax, query="OCCLUDED")` for shadow rays. Only those calls are timed; the first render of
each tile is timed separately in the same loop (neither the recording nor the replay is in it).

    python bench/floor.py                  # 640x512, spp 10 (a quarter of the workload's pixels)
    python bench/floor.py --full           # 1280x1024, spp 10 (the workload itself)
    python bench/floor.py --width 320 --height 256 --spp 2

The floor is what a renderer built on this Embree binding would pay for intersection alone, with
perfect culling (no hull restarts, no exact analytic tests, no shading, no numpy bookkeeping). It
is not a tight bound: closest-hit rays ask for the first *triangle*, hull faces included, which is
roughly what a hull-based tracer must find first; analytic planes are not in it (they cost rayfarm
a few numpy operations per ray and are not Embree's work).

Arrays: tracer/accel.py's EmbreeMesh hands its vertices and faces to embreex and keeps no
reference, so while the World is built this module swaps in a subclass that keeps them
(`vertices` float32 (n, 3), `faces` int32 (m, 3)); if EmbreeMesh ever keeps them itself under those
names, they are used as they are.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import os
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

from tracer import accel
from tracer import world as world_mod
from tracer.loading import load_scene
from tracer.render import render_tile
from tracer.tiles import tile_grid
from tracer.whitted import new_stats

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
RESULTS = BENCH / "results"

TILE = 64
DEFAULT_SIZE = (640, 512, 10)
FULL_SIZE = (1280, 1024, 10)


# --- the World, keeping Embree's input arrays ----------------------------------------------------
class _KeepingMesh(accel.EmbreeMesh):
    """EmbreeMesh that also keeps the float32 vertices and int32 faces it gave Embree."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        super().__init__(vertices, faces)
        self.vertices = np.ascontiguousarray(vertices, dtype=np.float32)
        self.faces = np.ascontiguousarray(faces, dtype=np.int32)


@contextlib.contextmanager
def keeping_meshes() -> Iterator[None]:
    """While active, Worlds are built with meshes that keep their arrays (see module docstring)."""
    saved = world_mod.EmbreeMesh
    world_mod.EmbreeMesh = _KeepingMesh
    try:
        yield
    finally:
        world_mod.EmbreeMesh = saved


@contextlib.contextmanager
def kernel_env(kernel: str | None) -> Iterator[None]:
    """While active, RAYFARM_KERNEL is `kernel` (the hits stage Worlds get; None: untouched)."""
    saved = os.environ.get("RAYFARM_KERNEL")
    if kernel is not None:
        os.environ["RAYFARM_KERNEL"] = kernel
    try:
        yield
    finally:
        if kernel is not None and saved is None:
            os.environ.pop("RAYFARM_KERNEL", None)
        elif kernel is not None:
            os.environ["RAYFARM_KERNEL"] = saved


def build_world(scene: Any, kernel: str | None = None) -> tuple[world_mod.World, float]:
    """World(scene) with meshes that keep their arrays, and the seconds it took; `kernel` sets
    RAYFARM_KERNEL for the build (None: as the environment has it)."""
    with keeping_meshes(), kernel_env(kernel):
        t0 = time.perf_counter()
        world = world_mod.World(scene)
        return world, time.perf_counter() - t0


def world_meshes(world: world_mod.World) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(name, float32 vertices, int32 faces) of every Embree mesh of the World.

    Either layout of tracer/intersect.py's Geometry: one mesh `embree` (exact triangles, then hull
    faces), or two, `exact` and `hulls.mesh`.
    """
    geo = world.geometry
    if hasattr(geo, "embree"):
        found = [("exact+hulls", geo.embree)]
    else:
        hulls = getattr(geo, "hulls", None)
        found = [("exact", geo.exact), ("hulls", hulls.mesh if hulls is not None else None)]
    out = []
    for name, mesh in found:
        if mesh is None:
            continue
        v, f = getattr(mesh, "vertices", None), getattr(mesh, "faces", None)
        if v is None or f is None:
            raise RuntimeError(
                f"the World's {name} EmbreeMesh keeps no vertices/faces: build it with build_world"
            )
        out.append((name, np.asarray(v, np.float32), np.asarray(f, np.int32)))
    return out


def floor_scene(world: world_mod.World) -> tuple[Any, Any, dict[str, int]]:
    """One plain embreex scene with every triangle of the World's Embree scenes, its mesh (keep a
    reference while the scene is used) and the face counts."""
    parts = world_meshes(world)
    counts = {name: len(f) for name, _, f in parts}
    scene = rtcore_scene.EmbreeScene()
    mesh = None
    if parts:
        verts = np.ascontiguousarray(np.concatenate([v for _, v, _ in parts]), dtype=np.float32)
        offsets = np.cumsum([0] + [len(v) for _, v, _ in parts[:-1]])
        faces = np.concatenate([f + off for (_, _, f), off in zip(parts, offsets, strict=True)])
        mesh = TriangleMesh(scene, verts, np.ascontiguousarray(faces, np.int32))
    return scene, mesh, counts


def count_upfront(geo: Any) -> list[int]:
    """Count the (ray, primitive) pairs the tracer tests up front (hulls that may hold a ray's
    origin) by wrapping this Geometry instance's `_upfront`; returns a one-element list that
    accumulates. Left alone (stays [0]) if the Geometry has no such method."""
    total = [0]
    inner = getattr(geo, "_upfront", None)
    if inner is None:
        return total

    def counted(*args: Any, **kw: Any) -> Any:
        rows, prims = inner(*args, **kw)
        total[0] += len(rows)
        return rows, prims

    geo._upfront = counted
    return total


def neighbour_stats(geo: Any) -> tuple[float, int] | None:
    """(mean, max) hull neighbours per sphere (itself included), from the Geometry's CSR."""
    start = getattr(geo, "nbr_start", None)
    if start is None and getattr(geo, "hulls", None) is not None:
        start = geo.hulls.nbr_start
    if start is None or geo.n_spheres == 0:
        return None
    cnt = np.diff(np.asarray(start))[: geo.n_spheres]
    if cnt.size == 0:  # no neighbour lists (the native kernel)
        return None
    return float(cnt.mean()), int(cnt.max())


# --- the measurement ----------------------------------------------------------------------------
def measure_floor(scene: Any, tile: int = TILE) -> dict[str, Any]:
    """Render a loaded tracer Scene tile by tile, replaying each tile's rays; the numbers."""
    # the floor scene: the numpy walk's Embree mesh (exact triangles and hull faces), whichever
    # hits stage renders (the native kernel has no hull faces to give it)
    hull_world, _ = build_world(scene, "numpy")
    floor, _mesh, faces = floor_scene(hull_world)
    del hull_world
    world, build_s = build_world(scene)
    geo = world.geometry
    geo.counters.__init__()
    upfront = count_upfront(geo)
    stats = new_stats()
    render_s = floor_s = closest_s = occluded_s = 0.0
    n_closest = n_occluded = closest_hits = occluded_hits = 0
    f32_max = accel.F32_MAX
    try:
        for rect in tile_grid(world.width, world.height, tile):
            t0 = time.perf_counter()
            render_tile(world, rect, stats)
            render_s += time.perf_counter() - t0
            # the same tile again, untimed, recording its rays (recording copies every batch,
            # and the native kernel's fused shading needs the unfused path to expose them)
            counted = copy.copy(geo.counters)
            geo.record = []
            render_tile(world, rect, new_stats())
            geo.counters = counted
            for kind, o, d, tmax in geo.record:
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
                    tm = np.minimum(tmax, f32_max).astype(np.float32)
                    t0 = time.perf_counter()
                    res = floor.run(o, d, dists=tm, query="OCCLUDED")
                    dt = time.perf_counter() - t0
                    occluded_s += dt
                    n_occluded += len(o)
                    occluded_hits += int(np.count_nonzero(res >= 0))
                floor_s += dt
            geo.record = None  # the next tile's timed render records nothing
    finally:
        geo.record = None
    c = geo.counters
    logical = n_closest + n_occluded
    return {
        "width": world.width,
        "height": world.height,
        "spp": world.spp,
        "max_depth": world.max_depth,
        "tile": tile,
        "faces": faces,
        "build_s": build_s,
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
        "hull_tests": c.hull_tests,
        "upfront_pairs": upfront[0],
        "neighbours_mean_max": neighbour_stats(geo),
        "hull_step_limit": c.hull_step_limit,
        "outside_embree_share": 1.0 - c.embree_s / render_s if render_s > 0 else None,
        "tracer_stats": stats,
        "kernel": type(geo).__name__,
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
    print(
        f"  floor scene: {faces} triangles; World build {r['build_s']:.2f} s "
        f"({r.get('kernel', 'Geometry')})"
    )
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
        ("tracer embree_s (s; native: the kernel's calls)", f"{r['embree_s']:.2f}"),
        ("tracer embree_rays", f"{r['embree_rays']:,}"),
        ("  embree_rays / logical ray", f"{r['embree_rays'] / r['rays_total']:.2f}"),
        ("  tracer embree_s / floor", f"{r['embree_s'] / r['floor_s']:.2f}"),
        ("hull_tests / logical ray", f"{r['hull_tests'] / r['rays_total']:.2f}"),
        ("  up-front (ray, hull) pairs / ray", f"{r['upfront_pairs'] / r['rays_total']:.2f}"),
        ("share outside Embree, 1 - embree_s/render_s", f"{r['outside_embree_share']:.1%}"),
    ]
    for name, val in rows:
        print(f"  {name:46}{val:>16}")
    if r["hull_step_limit"]:
        print(f"  warning: {r['hull_step_limit']} rays hit MAX_HULL_STEPS")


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
