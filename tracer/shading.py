"""Local illumination I = Ia + Idiff + Ispec with shadow rays, and the two secondary directions."""

from __future__ import annotations

import weakref

import numpy as np

from .native.hits import ShadingTable
from .spawn import SHADOW_BIAS, spawn
from .surfaces import Surface
from .vec import dot, keep, take
from .world import World

_tables: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # World → its ShadingTable


def surface_color(world: World, mat: np.ndarray, p_local: np.ndarray) -> np.ndarray:
    """The material colour, or its checker colour, at each point (k, 3)."""
    m = world.materials
    c = take(m.color, mat)
    chk = m.checker.take(mat)
    if chk.any():
        pw = world.to_world(p_local[chk])
        s = m.checker_size[mat[chk]][:, None]
        cells = np.floor(pw / s).sum(axis=1).astype(np.int64)
        odd = (cells & 1) == 1
        c[np.flatnonzero(chk)[odd]] = m.checker_color[mat[chk][odd]]
    return c


def local(
    world: World, s: Surface, n: np.ndarray, d: np.ndarray, color: np.ndarray, stats: dict
) -> np.ndarray:
    """ka·C·ambient + Σ unshadowed lights [kd·C·max(0, N·L) + ks·max(0, R·V)^n]·light (k, 3).

    n: unit shading normal facing against the ray d. No shadow ray is cast toward a light behind
    the surface (N·L <= 0) or from a material with kd = ks = 0: such a light adds nothing.
    R·V is evaluated as 2(N·L)(N·V) − L·V, the same quantity without building R. It runs fused
    in the compiled kernel (NativeHits.shade) from this module's table of the scene, except while
    the hits stage records its rays (bench/floor.py), which needs the shadow rays as arrays: then
    as local_arrays."""
    if world.hits.record is not None:
        return local_arrays(world, s, n, d, color, stats)
    return world.hits.shade(shading_table(world), s, n, d, color, stats)


def shading_table(world: World) -> ShadingTable:
    """The kernel's shading table of the world (built once per World)."""
    table = _tables.get(world)
    if table is None:
        m = world.materials
        table = _tables[world] = ShadingTable(
            m.ka, m.kd, m.ks, m.shininess, world.ambient, world.light_pos, world.light_color,
            1.0 - SHADOW_BIAS,
        )  # fmt: skip
    return table


def local_arrays(
    world: World, s: Surface, n: np.ndarray, d: np.ndarray, color: np.ndarray, stats: dict
) -> np.ndarray:
    """local() as numpy passes over the arrays, its shadow rays as one occlusion batch: the
    reference the kernel's fused shading is tested against."""
    mats = world.materials
    mat = s.mat
    kd, ks = mats.kd.take(mat), mats.ks.take(mat)
    out = (mats.ka.take(mat)[:, None] * color) * world.ambient
    lit_material = (kd > 0.0) | (ks > 0.0)
    ndv = -dot(n, d)
    # one shadow batch for every light
    segs = []
    for j in range(len(world.light_pos)):
        to_light = world.light_pos[j] - s.p
        with np.errstate(invalid="ignore", divide="ignore"):
            lvec = to_light / np.sqrt(dot(to_light, to_light))[:, None]
        ndl = dot(n, lvec)
        rows = np.flatnonzero(lit_material & (ndl > 0.0))
        if rows.size:
            segs.append((j, rows, take(lvec, rows), ndl.take(rows)))
    if not segs:
        return out
    lv_all = np.concatenate([lv for _, _, lv, _ in segs])
    rows_all = np.concatenate([rows for _, rows, _, _ in segs])
    light = np.concatenate([np.full(rows.size, j) for j, rows, _, _ in segs])
    origin, outward = spawn(take(s.p, rows_all), take(s.ng, rows_all), lv_all,
                            s.off.take(rows_all))  # fmt: skip
    # the shadow segment runs from the offset origin to the light itself
    reach = world.light_pos.take(light, axis=0) - origin
    reach_d = np.sqrt(dot(reach, reach))
    with np.errstate(invalid="ignore", divide="ignore"):
        aim = reach / reach_d[:, None]
    blocked = world.hits.occluded(
        origin, aim, reach_d * (1.0 - SHADOW_BIAS), s.prim.take(rows_all), outward
    )
    stats["shadow"] += rows_all.size
    at = 0
    for j, rows, lv, nd in segs:  # lights in order: each pixel sums them as it always has
        vis = ~blocked[at : at + rows.size]
        at += rows.size
        rows, lv, nd = keep(vis, rows, lv, nd)
        diffuse = kd.take(rows) * nd
        term = diffuse[:, None] * take(color, rows)
        ksr = ks.take(rows)
        spec = np.flatnonzero(ksr > 0.0)
        if spec.size:
            sr = rows.take(spec)
            rv = 2.0 * nd.take(spec) * ndv.take(sr) + dot(take(lv, spec), take(d, sr))
            shine = ksr.take(spec) * np.maximum(0.0, rv) ** mats.shininess.take(mat.take(sr))
            term[spec] += shine[:, None]
        out[rows] += term * world.light_color[j]
    return out


def reflect(d: np.ndarray, n: np.ndarray) -> np.ndarray:
    """D − 2(N·D)N."""
    return d - (2.0 * dot(n, d))[:, None] * n


def refract(d: np.ndarray, n: np.ndarray, eta: np.ndarray):
    """Snell's law for unit d against unit n facing it (N·D < 0), relative index eta.

    Returns (direction, tir): under total internal reflection the direction is the reflected one."""
    cosi = -dot(n, d)
    k = 1.0 - eta * eta * (1.0 - cosi * cosi)
    tir = k < 0.0
    t = eta[:, None] * d + (eta * cosi - np.sqrt(np.maximum(k, 0.0)))[:, None] * n
    t = np.where(tir[:, None], reflect(d, n), t)
    return t, tir
