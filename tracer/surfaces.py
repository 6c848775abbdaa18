"""Hits → surfaces: the point, normals, material and primitive id of each hit, for shading."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import cone, sphere
from .hits import CONE, PLANE, POLYGON, SPHERE, TRIANGLE, Hits, Primitives
from .spawn import offsets
from .vec import max_abs, normalize, take


@dataclass
class Surface:
    """What shading needs at each hit: point, unit geometric and shading normals, material."""

    p: np.ndarray  # (k, 3) normalised space
    ng: np.ndarray  # (k, 3) outward geometric normal (as the primitive defines it)
    ns: np.ndarray  # (k, 3) shading normal (interpolated for smooth triangles)
    mat: np.ndarray  # (k,) material index
    prim: np.ndarray  # (k,) primitive id rays leaving it carry (tracer/hits.py; −1 for planes)
    off: np.ndarray  # (k,) how far rays leaving it start off the surface (tracer/spawn.py)


def surfaces(prims: Primitives, h: Hits, rows: np.ndarray, o: np.ndarray, d: np.ndarray):
    """Surface data for the hit rays `rows` (rays o, d given for those rows).

    Kind by kind, only the kinds present, by index arrays (np.take, not fancy or boolean
    indexing on (n, 3) arrays); a batch of one kind is taken whole."""
    t, kind, idx = h.t.take(rows), h.kind.take(rows), h.idx.take(rows)
    p = o + t[:, None] * d
    k = len(rows)
    ng = np.empty((k, 3))
    mat = np.empty(k, np.int64)
    prim = np.full(k, -1, np.int64)
    size = np.empty(k)  # the primitive's magnitude (tracer/spawn.py)
    float32 = None  # hits on Embree's float32 triangles
    smooth = None
    n_a, n_s, n_c = prims.n_analytic, prims.n_spheres, prims.n_cones
    counts = np.bincount(kind, minlength=POLYGON + 1)
    for kd in np.flatnonzero(counts[1:]) + 1:  # kind 0 (a miss) is never among rows
        whole = counts[kd] == k
        sel = slice(None) if whole else np.flatnonzero(kind == kd)
        i = idx if whole else idx.take(sel)
        if kd == PLANE:
            ng[sel], mat[sel] = take(prims.plane_normal, i), prims.plane_mat.take(i)
            size[sel] = max_abs(take(prims.plane_point, i))
        elif kd == TRIANGLE:
            ng[sel], mat[sel] = take(prims.tri_ng, i), prims.tri_mat.take(i)
            size[sel] = max_abs(take(prims.tri_corners[:, 0], i))
            if not prims.tri_float64:
                float32 = kind == TRIANGLE
            prim[sel] = n_a + i
            r = rows if whole else rows.take(sel)
            u, v = h.u.take(r)[:, None], h.v.take(r)[:, None]
            vn = take(prims.tri_vn, i)
            smooth = (sel, normalize((1.0 - u - v) * vn[:, 0] + u * vn[:, 1] + v * vn[:, 2]))
        elif kd == SPHERE:
            pk = p if whole else take(p, sel)
            ng[sel] = sphere.normal(take(prims.sph_center, i), prims.sph_radius.take(i), pk)
            mat[sel], prim[sel] = prims.sph_mat.take(i), i
            size[sel] = prims.sph_radius.take(i)
        elif kd == CONE:
            pk = p if whole else take(p, sel)
            ng[sel] = cone.normal(take(prims.cone_base, i), take(prims.cone_axis, i),
                                  prims.cone_slope.take(i), prims.cone_r0.take(i), pk)  # fmt: skip
            mat[sel], prim[sel] = prims.cone_mat.take(i), i + n_s
            h = prims.cone_height.take(i)
            size[sel] = (h + prims.cone_r0.take(i)) + np.abs(prims.cone_slope.take(i)) * h
        else:
            ng[sel], mat[sel] = take(prims.polys.normal, i), prims.poly_mat.take(i)
            size[sel] = max_abs(take(prims.polys.point, i))
            prim[sel] = i + n_s + n_c
    ns = ng.copy()  # the shading normal: ng, but interpolated on (smooth) triangles
    if smooth is not None:
        ns[smooth[0]] = smooth[1]
    return Surface(p, ng, ns, mat, prim, offsets(o, t, p, size, float32))
