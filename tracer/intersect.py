"""Closest-hit and occlusion queries over every primitive of a scene (the "hits" stage).

All arrays are float64 in the scene's normalised space (see world.py); Embree sees them as float32.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .accel import MAX_HULL_STEPS, RESTART, Counters, EmbreeMesh, HullSet
from .geometry import cone, plane, sphere
from .geometry.polygon import Polygons
from .vec import dot, max_abs

# hit kinds
MISS, PLANE, TRIANGLE, SPHERE, CONE, POLYGON = 0, 1, 2, 3, 4, 5


@dataclass
class Hits:
    """Nearest hit of each ray: t (n,), kind (n,) int8, idx (n,) primitive index within its kind,
    u, v (n,) barycentrics of triangle hits."""

    t: np.ndarray
    kind: np.ndarray
    idx: np.ndarray
    u: np.ndarray
    v: np.ndarray


@dataclass
class Geometry:
    """Every primitive, grouped by kind, plus the two Embree scenes."""

    plane_point: np.ndarray  # (P, 3)
    plane_normal: np.ndarray  # (P, 3) unit
    tri_v0: np.ndarray  # (T, 3) first vertex of each exact triangle
    tri_ng: np.ndarray  # (T, 3) unit geometric normal
    exact: EmbreeMesh | None
    sph_center: np.ndarray  # (S, 3)
    sph_radius: np.ndarray  # (S,)
    cone_base: np.ndarray  # (C, 3)
    cone_axis: np.ndarray  # (C, 3) unit
    cone_height: np.ndarray  # (C,)
    cone_r0: np.ndarray  # (C,)
    cone_slope: np.ndarray  # (C,)
    polys: Polygons  # non-convex polygons (convex ones are exact triangle fans)
    hulls: HullSet | None
    counters: Counters

    # analytic ids: spheres [0, S), cones [S, S + C), polygons [S + C, ...)
    @property
    def n_spheres(self) -> int:
        return len(self.sph_radius)

    @property
    def n_cones(self) -> int:
        return len(self.cone_height)

    def analytic_kind(self, g: np.ndarray) -> np.ndarray:
        s, c = self.n_spheres, self.n_cones
        return np.where(g < s, SPHERE, np.where(g < s + c, CONE, POLYGON)).astype(np.int8)

    def analytic_local(self, g: np.ndarray) -> np.ndarray:
        s, c = self.n_spheres, self.n_cones
        return np.where(g < s, g, np.where(g < s + c, g - s, g - s - c))

    def test(self, g: np.ndarray, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Exact t of ray k against analytic primitive g[k] (inf for a miss)."""
        self.counters.hull_tests += len(g)
        t = np.full(len(g), np.inf)
        s, c = self.n_spheres, self.n_cones
        m = g < s
        if m.any():
            i = g[m]
            t[m] = sphere.intersect(self.sph_center[i], self.sph_radius[i], o[m], d[m])
        m = (g >= s) & (g < s + c)
        if m.any():
            i = g[m] - s
            t[m] = cone.intersect(
                self.cone_base[i], self.cone_axis[i], self.cone_height[i], self.cone_r0[i],
                self.cone_slope[i], o[m], d[m],
            )  # fmt: skip
        m = g >= s + c
        if m.any():
            t[m] = self.polys.intersect(g[m] - s - c, o[m], d[m])
        return t

    # -- closest hit -----------------------------------------------------------------------
    def closest(self, o: np.ndarray, d: np.ndarray, origin: np.ndarray) -> Hits:
        """Nearest hit along unit rays o + t·d, t > 0. origin (n,): analytic id the ray leaves
        from (−1 for none), whose hull neighbours are tested up front."""
        n = len(o)
        h = Hits(np.full(n, np.inf), np.zeros(n, np.int8), np.full(n, -1, np.int64),
                 np.zeros(n), np.zeros(n))  # fmt: skip
        for j in range(len(self.plane_point)):
            tj = plane.intersect(self.plane_point[j], self.plane_normal[j], o, d)
            better = tj < h.t
            h.t[better] = tj[better]
            h.kind[better] = PLANE
            h.idx[better] = j
        if self.exact is not None:
            tf, prim, u, v = self.exact.intersect(o, d, h.t, self.counters)
            rows = np.flatnonzero(prim >= 0)
            f = prim[rows]
            ng = self.tri_ng[f]
            t64 = dot(self.tri_v0[f] - o[rows], ng) / dot(d[rows], ng)  # float64 refinement
            t64 = np.where(np.isfinite(t64) & (t64 > 0.0), t64, tf[rows].astype(np.float64))
            better = t64 < h.t[rows]
            rows, f = rows[better], f[better]
            h.t[rows] = t64[better]
            h.kind[rows] = TRIANGLE
            h.idx[rows] = f
            h.u[rows] = u[rows]
            h.v[rows] = v[rows]
        if self.hulls is not None:
            self._closest_analytic(o, d, origin, h)
        return h

    def _take(self, h: Hits, rows: np.ndarray, g: np.ndarray, t: np.ndarray) -> None:
        better = t < h.t[rows]
        rows, g = rows[better], g[better]
        h.t[rows] = t[better]
        h.kind[rows] = self.analytic_kind(g)
        h.idx[rows] = self.analytic_local(g)

    def _upfront(self, o, d, origin):
        """(rows, prims) pairs to test before the hull walk: hulls that may hold the origin."""
        hs = self.hulls
        rows = np.flatnonzero(origin >= 0)
        g = origin[rows]
        cnt = hs.nbr_start[g + 1] - hs.nbr_start[g]
        r = np.repeat(rows, cnt)
        first = np.repeat(hs.nbr_start[g] - np.cumsum(cnt) + cnt, cnt)
        p = hs.nbr[first + np.arange(r.size)]
        if len(hs.eye_prims):
            eye_rows = np.flatnonzero(origin < 0)
            r = np.concatenate([r, np.repeat(eye_rows, len(hs.eye_prims))])
            p = np.concatenate([p, np.tile(hs.eye_prims, len(eye_rows))])
        return r, p

    def _closest_analytic(self, o, d, origin, h: Hits) -> None:
        hs = self.hulls
        r, p = self._upfront(o, d, origin)
        if r.size:
            t = self.test(p, o[r], d[r])
            order = np.lexsort((t, r))  # per row, the smallest t first
            r, p, t = r[order], p[order], t[order]
            first = np.ones(r.size, bool)
            first[1:] = r[1:] != r[:-1]
            self._take(h, r[first], p[first], t[first])
        rows = np.arange(len(o))
        t_lo = np.zeros(len(o))
        last = np.full(len(o), -1, np.int32)
        for _ in range(MAX_HULL_STEPS):
            if rows.size == 0:
                return
            oo = o[rows] + t_lo[:, None] * d[rows]
            tf, face, _, _ = hs.mesh.intersect(oo, d[rows], h.t[rows] - t_lo, self.counters)
            hit = face >= 0
            rows, t_lo, tf, face, oo = rows[hit], t_lo[hit], tf[hit], face[hit], oo[hit]
            g = hs.owner[face]
            self._take(h, rows, g, self.test(g, o[rows], d[rows]))
            step = RESTART * np.maximum(1.0, max_abs(oo)) * np.where(face == last[hit], 64, 1)
            t_lo = t_lo + tf.astype(np.float64) + step
            keep = t_lo < h.t[rows]
            last = face[keep]
            rows, t_lo = rows[keep], t_lo[keep]
        self.counters.hull_step_limit += rows.size

    # -- occlusion ---------------------------------------------------------------------------
    def occluded(self, o: np.ndarray, d: np.ndarray, dist: np.ndarray, origin: np.ndarray):
        """True where anything lies on o + t·d for 0 < t < dist (shadow rays)."""
        n = len(o)
        blocked = np.zeros(n, bool)
        for j in range(len(self.plane_point)):
            blocked |= plane.intersect(self.plane_point[j], self.plane_normal[j], o, d) < dist
        if self.exact is not None:
            rows = np.flatnonzero(~blocked)
            blocked[rows] = self.exact.occluded(o[rows], d[rows], dist[rows], self.counters)
        if self.hulls is not None:
            hs = self.hulls
            r, p = self._upfront(o, d, origin)
            if r.size:
                live = ~blocked[r]
                r, p = r[live], p[live]
                hit = self.test(p, o[r], d[r]) < dist[r]
                blocked[r[hit]] = True
            rows = np.flatnonzero(~blocked)
            t_lo = np.zeros(rows.size)
            last = np.full(rows.size, -1, np.int32)
            for _ in range(MAX_HULL_STEPS):
                if rows.size == 0:
                    break
                oo = o[rows] + t_lo[:, None] * d[rows]
                tf, face, _, _ = hs.mesh.intersect(oo, d[rows], dist[rows] - t_lo, self.counters)
                hit = face >= 0
                rows, t_lo, tf, face, oo = rows[hit], t_lo[hit], tf[hit], face[hit], oo[hit]
                g = hs.owner[face]
                inside = self.test(g, o[rows], d[rows]) < dist[rows]
                blocked[rows[inside]] = True
                step = RESTART * np.maximum(1.0, max_abs(oo)) * np.where(face == last[hit], 64, 1)
                t_lo = t_lo + tf.astype(np.float64) + step
                keep = ~inside & (t_lo < dist[rows])
                last = face[keep]
                rows, t_lo = rows[keep], t_lo[keep]
            self.counters.hull_step_limit += rows.size
        return blocked
