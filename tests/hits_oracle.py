"""A brute-force hits stage: every ray against every primitive, by tracer/geometry/*.py.

The kernel (tracer/native/kernel.c) computes each analytic test by the same float64 operations
as tracer/geometry/*.py, refines a triangle hit's t on the triangle's plane, and gives an exact
tie to the lower (kind, index), and never tests the surface a ray leaves (an analytic one on its
outer side, a triangle on either). This oracle does the same with no acceleration structure at all,
so the kernel's t, kind and index must equal it bit for bit; only triangle barycentrics differ
(Embree's are float32, these float64). Pairs are tested in chunks to bound memory.
"""

from __future__ import annotations

import numpy as np

from tracer.geometry import cone, plane, sphere, triangle
from tracer.hits import CONE, PLANE, POLYGON, SPHERE, TRIANGLE, Hits, Primitives

CHUNK = 1 << 20  # (ray, primitive) pairs per numpy pass


def _pairs(n: int, k: int):
    """(ray rows, primitive indices) of all n × k pairs, in chunks of about CHUNK."""
    per = max(1, CHUNK // max(n, 1))
    for a in range(0, k, per):
        ids = np.arange(a, min(a + per, k))
        yield np.tile(np.arange(n), ids.size), np.repeat(ids, n)


def _triangle_t(prims: Primitives, f, o, d):
    """The kernel's triangle t: Möller-Trumbore decides the hit, the plane gives t."""
    t, u, v = triangle.intersect(prims.tri_corners[f], o, d)
    v0, ng = prims.tri_corners[f, 0], prims.tri_ng[f]
    with np.errstate(divide="ignore", invalid="ignore"):
        tp = ((v0 - o) * ng).sum(axis=1) / (d * ng).sum(axis=1)
    tp = np.where(np.isfinite(tp) & (tp > 0.0), tp, t)
    return np.where(np.isfinite(t), tp, np.inf), u, v


def _tests(prims: Primitives):
    """(kind, count, first analytic id or None, t(i, o, d) -> (t, u, v)) in (kind) order."""
    s, c = prims.n_spheres, prims.n_cones
    z = np.zeros(0)

    def sph(i, o, d):
        return sphere.intersect(prims.sph_center[i], prims.sph_radius[i], o, d), z, z

    def con(i, o, d):
        t = cone.intersect(prims.cone_base[i], prims.cone_axis[i], prims.cone_height[i],
                           prims.cone_r0[i], prims.cone_slope[i], o, d)  # fmt: skip
        return t, z, z

    def pol(i, o, d):
        return prims.polys.intersect(i, o, d), z, z

    def tri(i, o, d):
        return _triangle_t(prims, i, o, d)

    return [
        (TRIANGLE, prims.n_triangles, prims.n_analytic, tri),
        (SPHERE, s, 0, sph),
        (CONE, c, s, con),
        (POLYGON, len(prims.polys.edge_count), s + c, pol),
    ]


def _skip(rows, i, first, origin, outward, flat=False):
    """Pairs the kernel does not test: a ray leaving primitive `first + i` to its outer side
    (`flat`, a triangle: to either side)."""
    own = origin[rows] == first + i
    if flat:
        return own
    if outward is None:
        return np.zeros(rows.size, bool)
    return outward[rows] & own


def closest(prims: Primitives, o, d, origin, outward=None) -> Hits:
    n = len(o)
    h = Hits(np.full(n, np.inf), np.zeros(n, np.int8), np.full(n, -1, np.int64), np.zeros(n),
             np.zeros(n))  # fmt: skip
    for j in range(len(prims.plane_point)):  # planes first: kind 1
        t = plane.intersect(prims.plane_point[j], prims.plane_normal[j], o, d)
        better = t < h.t
        h.t[better], h.kind[better], h.idx[better] = t[better], PLANE, j
    for kind, count, first, test in _tests(prims):
        for rows, i in _pairs(n, count):
            t, u, v = test(i, o[rows], d[rows])
            t = np.where(_skip(rows, i, first, origin, outward, kind == TRIANGLE), np.inf, t)
            # strictly nearer, or an exact tie with a higher (kind, index) so far
            better = (t < h.t[rows]) | ((t == h.t[rows]) & np.isfinite(t) & (
                (kind < h.kind[rows]) | ((kind == h.kind[rows]) & (i < h.idx[rows]))))  # fmt: skip
            # one ray may appear several times in a chunk: keep its best (t, index) pair
            r, t, i = rows[better], t[better], i[better]
            if kind == TRIANGLE:
                u, v = u[better], v[better]
            order = np.lexsort((i, t, r))
            first_of = np.ones(order.size, bool)
            first_of[1:] = r[order][1:] != r[order][:-1]
            sel = order[first_of]
            r = r[sel]
            h.t[r], h.kind[r], h.idx[r] = t[sel], kind, i[sel]
            if kind == TRIANGLE:
                h.u[r], h.v[r] = u[sel], v[sel]
    return h


def occluded(prims: Primitives, o, d, dist, origin, outward=None) -> np.ndarray:
    n = len(o)
    blocked = np.zeros(n, bool)
    for j in range(len(prims.plane_point)):
        blocked |= plane.intersect(prims.plane_point[j], prims.plane_normal[j], o, d) < dist
    for kind, count, first, test in _tests(prims):
        for rows, i in _pairs(n, count):
            t = test(i, o[rows], d[rows])[0]
            hit = (t < dist[rows]) & ~_skip(rows, i, first, origin, outward, kind == TRIANGLE)
            blocked[rows[hit]] = True
    return blocked
