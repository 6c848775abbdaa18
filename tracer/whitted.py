"""The seeds' raytrace(ray), as a bounded loop over depth on arrays of rays.

color = local + kr·raytrace(reflected) + kt·raytrace(refracted) is unrolled: every generation of
rays carries the product of the k's that led to it (`weight`) and the sample it belongs to; each
generation adds weight × (local or background) to its sample. Children are appended reflected-first,
so the order of additions per sample depends only on its own ray tree, never on the batch.

Adaptive depth (``image.min_weight`` = w_min > 0): a child whose weight would fall below w_min is
not spawned, not traced and not counted: its term kr·raytrace(...) or kt·raytrace(...) is dropped.
Each dropped subtree is worth at most weight × (largest radiance it could return), so the bias is
bounded by w_min times that radiance per dropped ray. At w_min = 0 (the default) nothing is tested
and the trace is exactly the unbounded-by-weight one.
"""

from __future__ import annotations

import weakref

import numpy as np

from . import shading
from .native.trace import TraceTable
from .radiosity_gather import extension_light
from .spawn import spawn
from .surfaces import surfaces
from .vec import dot, normalize, take
from .world import World

RAY_KINDS = ("eye", "shadow", "reflected", "refracted")
_trace_tables: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # World → TraceTable
_camera_arrays: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # World → its camera


def new_stats() -> dict:
    return dict.fromkeys(RAY_KINDS, 0)


def _accumulate(out: np.ndarray, sample: np.ndarray, rgb: np.ndarray) -> None:
    n = len(out)
    for c in range(3):
        out[:, c] += np.bincount(sample, weights=rgb[:, c], minlength=n)


def trace(
    world: World, o: np.ndarray, d: np.ndarray, stats: dict, min_weight: float | None = None
) -> np.ndarray:
    """Radiance (n, 3) float64 of unit rays o (n, 3) + t·d (n, 3) (normalised space).

    `stats` gets the rays traced added (eye = n; shadow, reflected, refracted: see shading.local
    and below; a kt ray that total internal reflection turns back counts as refracted).
    `min_weight` overrides the scene's ``image.min_weight`` (adaptive depth, module docstring).
    The depth loop runs in the compiled kernel (tracer/native/trace.c), bit for bit
    trace_arrays, except while the hits stage records its rays (bench/floor.py) and in a scene
    with emission or radiosity (the kernel has neither): then as trace_arrays itself."""
    if min_weight is None:
        min_weight = float(world.scene.image.min_weight)
    if world.hits.record is not None or world.extended:
        return trace_arrays(world, o, d, stats, min_weight)
    return world.hits.trace(shading.shading_table(world), trace_table(world), o, d, min_weight,
                            stats)  # fmt: skip


def trace_camera(
    world: World,
    rows: np.ndarray,
    cols: np.ndarray,
    sx: np.ndarray,
    sy: np.ndarray,
    stats: dict,
    min_weight: float | None = None,
) -> np.ndarray:
    """Radiance (k·spp, 3) float64 of the camera's rays through offsets (sx, sy) (k, spp) in
    pixels (rows, cols) (k,), pixel by pixel: trace() of world.camera.directions from its eye,
    the rays made in the kernel (tracer/native/camera.c) unless the hits stage records or the
    scene has emission or radiosity (trace_arrays)."""
    if min_weight is None:
        min_weight = float(world.scene.image.min_weight)
    if world.hits.record is not None or world.extended:
        spp = sx.shape[1]
        dirs = world.camera.directions(np.repeat(rows, spp), np.repeat(cols, spp), sx.ravel(),
                                       sy.ravel())  # fmt: skip
        orig = np.broadcast_to(world.camera.eye, dirs.shape).copy()
        return trace_arrays(world, orig, dirs, stats, min_weight)
    return world.hits.trace_camera(shading.shading_table(world), trace_table(world),
                                   _cameras(world), rows, cols, sx, sy, min_weight,
                                   stats)  # fmt: skip


def _cameras(world: World) -> np.ndarray:
    cam = _camera_arrays.get(world)
    if cam is None:
        cam = _camera_arrays[world] = world.camera.as_array()
    return cam


def trace_table(world: World) -> TraceTable:
    """The kernel's depth-loop table of the world (built once per World)."""
    table = _trace_tables.get(world)
    if table is None:
        m, p = world.materials, world.prims
        table = _trace_tables[world] = TraceTable(
            color=m.color, kr=m.kr, kt=m.kt, ior=m.ior, checker=m.checker,
            checker_color=m.checker_color, checker_size=m.checker_size,
            plane_mat=p.plane_mat, tri_mat=p.tri_mat, sph_mat=p.sph_mat, cone_mat=p.cone_mat,
            poly_mat=p.poly_mat, tri_vn=p.tri_vn, background=world.background,
            centre=np.broadcast_to(world.centre, 3), scale=world.scale,
            max_depth=world.max_depth,
        )  # fmt: skip
    return table


def trace_arrays(world: World, o: np.ndarray, d: np.ndarray, stats: dict,
                 min_weight: float) -> np.ndarray:  # fmt: skip
    """trace() as numpy passes over the arrays, generation by generation: the reference the
    kernel's depth loop is tested against, and what runs while the hits stage records."""
    n = len(o)
    out = np.zeros((n, 3))
    sample = np.arange(n)  # which output row each ray adds to
    weight = np.ones(n)  # product of kr / kt along the ray's path
    origin = np.full(n, -1, np.int64)  # primitive each ray leaves from (tracer/hits.py)
    outward = None  # whether it leaves that primitive's outer side
    mats = world.materials
    stats["eye"] += n
    for depth in range(world.max_depth + 1):
        if len(o) == 0:
            break
        hits = world.hits.closest(o, d, origin, outward)
        miss = hits.kind == 0
        if miss.any():
            _accumulate(out, sample[miss], weight[miss][:, None] * world.background)
        rows = np.flatnonzero(~miss)
        if rows.size == 0:
            break
        dh = take(d, rows)
        s = surfaces(world.prims, hits, rows, take(o, rows), dh)
        facing = np.where(dot(s.ns, dh) > 0.0, -1.0, 1.0)
        nf = s.ns * facing[:, None]
        color = shading.surface_color(world, s.mat, s.p)
        w, srow = weight.take(rows), sample.take(rows)
        _accumulate(out, srow, w[:, None] * shading.local(world, s, nf, dh, color, stats))
        if world.extended:  # emission, radiosity (scene-v1 extensions; off in v1 scenes)
            _accumulate(out, srow, w[:, None] * extension_light(world, s, hits, rows, dh, color))
        if depth == world.max_depth:
            break
        kr, kt = mats.kr.take(s.mat), mats.kt.take(s.mat)
        refl = np.flatnonzero(kr > 0.0)
        refr = np.flatnonzero(kt > 0.0)
        if min_weight > 0.0:  # adaptive depth: no child lighter than min_weight
            refl = refl[w[refl] * kr[refl] >= min_weight]
            refr = refr[w[refr] * kt[refr] >= min_weight]
        rd = shading.reflect(take(dh, refl), take(nf, refl))
        dt, nt = take(dh, refr), take(nf, refr)
        entering = dot(take(s.ng, refr), dt) < 0.0
        ior = mats.ior.take(s.mat.take(refr))
        td, _ = shading.refract(dt, nt, np.where(entering, 1.0 / ior, ior))
        stats["reflected"] += refl.size
        stats["refracted"] += refr.size
        # unit to the last bit: the tests take d to be unit, and the drift of |d| over bounces
        # would move hit points off their surfaces by as much (tracer/spawn.py)
        new_d = normalize(np.concatenate([rd, td]))
        both = np.concatenate([refl, refr])
        o, outward = spawn(take(s.p, both), take(s.ng, both), new_d, s.off.take(both))
        d = new_d
        weight = np.concatenate([w.take(refl) * kr.take(refl), w.take(refr) * kt.take(refr)])
        sample = srow.take(both)
        origin = s.prim.take(both)
    return out
