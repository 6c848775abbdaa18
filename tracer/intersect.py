"""Closest-hit and occlusion queries over every primitive of a scene (the "hits" stage).

All arrays are float64 in the scene's normalised space (see world.py); Embree sees them as float32.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .accel import MAX_HULL_STEPS, RESTART, Counters, EmbreeMesh, csr_entries
from .geometry import cone, plane, sphere, triangle
from .geometry.polygon import Polygons
from .vec import dot, keep, max_abs, take

# hit kinds
MISS, PLANE, TRIANGLE, SPHERE, CONE, POLYGON = 0, 1, 2, 3, 4, 5


def nearest_per_row(r: np.ndarray, t: np.ndarray, *more: np.ndarray):
    """Of (row, t, ...) candidates, each row's one with the smallest t: (r, t, *more) sorted
    by row. Ties keep the earlier candidate."""
    order = np.lexsort((t, r))
    r, t = r[order], t[order]
    first = np.ones(r.size, bool)
    first[1:] = r[1:] != r[:-1]
    return keep(first, r, t, *[m[order] for m in more])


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
    """Every primitive, grouped by kind, and one Embree scene over all of their faces.

    Embree's faces [0, n_exact) are exact triangles (triangle sets, meshes, convex polygon fans);
    faces from n_exact on are hull faces around analytic primitives (see accel.py). Analytic ids:
    spheres [0, S), cones [S, S + C), non-convex polygons [S + C, ...).
    """

    plane_point: np.ndarray  # (P, 3)
    plane_normal: np.ndarray  # (P, 3) unit
    tri_v0: np.ndarray  # (T, 3) first vertex of each exact triangle
    tri_ng: np.ndarray  # (T, 3) unit geometric normal
    sph_center: np.ndarray  # (S, 3)
    sph_radius: np.ndarray  # (S,)
    cone_base: np.ndarray  # (C, 3)
    cone_axis: np.ndarray  # (C, 3) unit
    cone_height: np.ndarray  # (C,)
    cone_r0: np.ndarray  # (C,)
    cone_slope: np.ndarray  # (C,)
    polys: Polygons  # non-convex polygons (convex ones are exact triangle fans)
    embree: EmbreeMesh | None = None  # all faces: exact triangles, then hull faces
    hull_owner: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # (H,)
    nbr_start: np.ndarray = field(default_factory=lambda: np.zeros(1, np.int64))  # CSR
    nbr: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    isolated: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))  # hull overlaps nothing
    eye_prims: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    ball_c: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # hull bounding balls
    ball_r: np.ndarray = field(default_factory=lambda: np.zeros(0))
    light_hulls: list = field(default_factory=list)  # per light: hulls whose ball holds it
    # coplanar partners of each non-convex polygon (CSR by polygon): the surfaces lying in its
    # plane over its rectangle, analytic ids or A + j for the exact triangle flat_face[j]
    flat_start: np.ndarray = field(default_factory=lambda: np.zeros(1, np.int64))
    flat_nbr: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    flat_corners: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 3)))
    flat_face: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    # per flat_nbr entry: the partner's box, padded
    flat_lo: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    flat_hi: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    counters: Counters = field(default_factory=Counters)
    record: list | None = None  # when a list, every query's rays are appended (benchmarks)

    def commit(self) -> None:
        """Build Embree's BVH now (it is built lazily on the first query)."""
        if self.embree is not None:
            self.embree.commit()

    @property
    def n_exact(self) -> int:
        return len(self.tri_v0)

    @property
    def n_spheres(self) -> int:
        return len(self.sph_radius)

    @property
    def n_cones(self) -> int:
        return len(self.cone_height)

    @property
    def n_analytic(self) -> int:
        return self.n_spheres + self.n_cones + len(self.polys.edge_count)

    def analytic_kind(self, g: np.ndarray) -> np.ndarray:
        s, c = self.n_spheres, self.n_cones
        return np.where(g < s, SPHERE, np.where(g < s + c, CONE, POLYGON)).astype(np.int8)

    def analytic_local(self, g: np.ndarray) -> np.ndarray:
        s, c = self.n_spheres, self.n_cones
        return np.where(g < s, g, np.where(g < s + c, g - s, g - s - c))

    def test(self, g: np.ndarray, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Exact t of ray k against analytic primitive g[k] (inf for a miss)."""
        self.counters.hull_tests += len(g)
        s, c = self.n_spheres, self.n_cones
        if s == self.n_analytic:  # spheres only: no masks
            return sphere.intersect(take(self.sph_center, g), self.sph_radius.take(g), o, d)
        if s + c == self.n_analytic and (g >= s).all():  # cones only
            i = g - s
            return cone.intersect(
                take(self.cone_base, i), take(self.cone_axis, i), self.cone_height.take(i),
                self.cone_r0.take(i), self.cone_slope.take(i), o, d,
            )  # fmt: skip
        t = np.full(len(g), np.inf)
        m = np.flatnonzero(g < s)
        if m.size:
            i = g.take(m)
            t[m] = sphere.intersect(take(self.sph_center, i), self.sph_radius.take(i),
                                    take(o, m), take(d, m))  # fmt: skip
        m = np.flatnonzero((g >= s) & (g < s + c))
        if m.size:
            i = g.take(m) - s
            t[m] = cone.intersect(
                take(self.cone_base, i), take(self.cone_axis, i), self.cone_height.take(i),
                self.cone_r0.take(i), self.cone_slope.take(i), take(o, m), take(d, m),
            )  # fmt: skip
        m = np.flatnonzero(g >= s + c)
        if m.size:
            t[m] = self.polys.intersect(g.take(m) - s - c, take(o, m), take(d, m))
        return t

    def _planes(self, o: np.ndarray, d: np.ndarray, h: Hits) -> None:
        for j in range(len(self.plane_point)):
            tj = plane.intersect(self.plane_point[j], self.plane_normal[j], o, d)
            better = tj < h.t
            h.t[better] = tj[better]
            h.kind[better] = PLANE
            h.idx[better] = j

    def _refine(self, f: np.ndarray, o: np.ndarray, d: np.ndarray, t32: np.ndarray):
        """float64 t of rays (o, d) on exact triangles f, from the triangle's plane."""
        ng = self.tri_ng[f]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = dot(self.tri_v0[f] - o, ng) / dot(d, ng)
        return np.where(np.isfinite(t) & (t > 0.0), t, t32)

    def _upfront(self, o: np.ndarray, origin: np.ndarray, outward: np.ndarray | None):
        """(rows, prims) to test before the walk: every hull that may hold the ray's origin.

        origin ids: analytic primitives [0, A), exact triangles A + f; each has a list of the
        hulls that may hold a point of its surface (planes have none: −1).

        A ray leaving its primitive to the outside (outward) cannot meet it again: every analytic
        primitive is convex seen from outside (sphere, the solid of a frustum) or flat."""
        rows = np.flatnonzero(origin >= 0)
        g = origin[rows]
        k, e = csr_entries(self.nbr_start, g)
        r, p = rows.take(k), self.nbr.take(e)
        if outward is not None:
            keep = ~(outward[r] & (p == origin[r]))
            r, p = r[keep], p[keep]
        if r.size:  # only hulls whose bounding ball holds this ray's origin
            w = o[r] - self.ball_c[p]
            keep = dot(w, w) <= self.ball_r[p] * self.ball_r[p]
            r, p = r[keep], p[keep]
        if len(self.eye_prims):
            eye_rows = np.flatnonzero(origin < 0)
            r = np.concatenate([r, np.repeat(eye_rows, len(self.eye_prims))])
            p = np.concatenate([p, np.tile(self.eye_prims, len(eye_rows))])
        return r, p

    def _start(self, o, d, origin, outward, rows: np.ndarray) -> np.ndarray:
        """Where each ray's hull walk starts: past its own hull's bounding ball for a ray leaving
        an isolated primitive outward (that ball holds no other surface), else at 0."""
        t_lo = np.zeros(rows.size)
        if outward is None or not self.isolated.any():
            return t_lo
        g = origin[rows]
        sel = np.flatnonzero(outward[rows] & (g >= 0) & (g < self.n_analytic))
        sel = sel[self.isolated[g[sel]]]
        if sel.size:
            r, gs = rows[sel], g[sel]
            oc = o[r] - self.ball_c[gs]
            b = dot(oc, d[r])
            c = dot(oc, oc) - self.ball_r[gs] * self.ball_r[gs]
            t_lo[sel] = np.maximum(0.0, -b + np.sqrt(np.maximum(b * b - c, 0.0)))
        return t_lo

    def _partners(self, rows: np.ndarray, g: np.ndarray, at: np.ndarray):
        """(rows, ids): each ray beside every coplanar partner of the hull primitive g it passed
        at the point `at` whose (padded) box holds that point.

        A non-convex polygon's hull is its flat bounding rectangle. A ray that crosses it and
        misses the polygon restarts a step past it, which would also step past any surface in
        the same plane (a tie Embree may break either way): a hole. Its partners are tested
        instead, exactly; one whose box does not hold the crossing point cannot be hit there."""
        k = g - (self.n_spheres + self.n_cones)
        sel = np.flatnonzero(k >= 0)
        rows, k, at = rows[sel], k[sel], at[sel]
        j, e = csr_entries(self.flat_start, k)
        r, pt = rows.take(j), take(at, j)
        inside = ((pt >= self.flat_lo[e]) & (pt <= self.flat_hi[e])).all(axis=1)
        return r[inside], self.flat_nbr[e[inside]]

    def _test_any(self, p: np.ndarray, o: np.ndarray, d: np.ndarray):
        """(t, u, v) of rays against ids p: analytic (< A) or coplanar triangles (A + j)."""
        a = self.n_analytic
        t, u, v = np.full(len(p), np.inf), np.zeros(len(p)), np.zeros(len(p))
        m = p < a
        if m.any():
            t[m] = self.test(p[m], o[m], d[m])
        m = ~m
        if m.any():
            t[m], u[m], v[m] = triangle.intersect(self.flat_corners[p[m] - a], o[m], d[m])
        return t, u, v

    def _test_hulls(self, rows, g, o, d, t_face):
        """Exact t of each row's hull primitive g (met at t_face) and, where g is a polygon with
        coplanar partners near that point, of the partners, in one batch: (t (n,), None or
        (partner rows r (local), ids p, t_p, u_p, v_p))."""
        n = len(rows)
        orow, drow = take(o, rows), take(d, rows)
        if not self.flat_nbr.size:
            return self.test(g, orow, drow), None
        r, p = self._partners(np.arange(n), g, orow + t_face[:, None] * drow)
        if r.size == 0:
            return self.test(g, orow, drow), None
        t, u, v = self._test_any(np.concatenate([g, p]), np.concatenate([orow, take(orow, r)]),
                                 np.concatenate([drow, take(drow, r)]))  # fmt: skip
        return t[:n], (r, p, t[n:], u[n:], v[n:])

    def _take_partners(self, h: Hits, rows, part) -> None:
        """Keep partner hits (from _test_hulls) that beat each row's current best."""
        r, p, t, u, v = part
        r = rows[r]
        r, t, p, u, v = nearest_per_row(r, t, p, u, v)
        r, p, t, u, v = keep(t < h.t[r], r, p, t, u, v)
        a = self.n_analytic
        tri = p >= a
        h.t[r] = t
        h.u[r] = u
        h.v[r] = v
        h.kind[r[tri]] = TRIANGLE
        h.idx[r[tri]] = self.flat_face[p[tri] - a]
        h.kind[r[~tri]] = self.analytic_kind(p[~tri])
        h.idx[r[~tri]] = self.analytic_local(p[~tri])

    def _take(self, h: Hits, rows: np.ndarray, g: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Keep analytic hits that beat the current best; returns which did."""
        better = t < h.t[rows]
        r, gb = rows[better], g[better]
        h.t[r] = t[better]
        h.kind[r] = self.analytic_kind(gb)
        h.idx[r] = self.analytic_local(gb)
        return better

    # -- closest hit -----------------------------------------------------------------------
    def closest(
        self, o: np.ndarray, d: np.ndarray, origin: np.ndarray, outward: np.ndarray | None = None
    ) -> Hits:
        """Nearest hit along unit rays o + t·d, t > 0. origin (n,): analytic id each ray leaves
        from (−1 for none); the hulls that may hold it are tested up front. outward (n,) bool:
        the ray leaves its primitive's outer side (optional: saves testing it again)."""
        n = len(o)
        if self.record is not None:
            self.record.append(("closest", o.astype(np.float32), d.astype(np.float32), None))
        h = Hits(np.full(n, np.inf), np.zeros(n, np.int8), np.full(n, -1, np.int64),
                 np.zeros(n), np.zeros(n))  # fmt: skip
        self._planes(o, d, h)
        if self.n_analytic:
            r, p = self._upfront(o, origin, outward)
            if r.size:
                self.counters.upfront_tests += r.size
                t = self.test(p, take(o, r), take(d, r))
                r, t, p = nearest_per_row(r, t, p)
                self._take(h, r, p, t)
        if self.embree is None:
            return h
        n_exact = self.n_exact
        rows = np.arange(n)
        t_lo = self._start(o, d, origin, outward, rows)
        offset = bool(t_lo.any())
        if offset:
            rows, t_lo = keep(t_lo < h.t, rows, t_lo)
        last = np.full(rows.size, -1, np.int32)
        walked = np.zeros(n, bool)  # rays that stepped past a hull face at least once
        for step_no in range(MAX_HULL_STEPS):
            if rows.size == 0:
                break
            orow, drow = (take(o, rows), take(d, rows)) if step_no or offset else (o, d)
            oo = orow + t_lo[:, None] * drow if step_no or offset else o
            tf, face, u, v = self.embree.intersect(oo, drow, h.t[rows] - t_lo, self.counters)
            scale = np.maximum(1.0, max_abs(oo))
            hit = face >= 0
            rows, t_lo, tf, face, last, scale, u, v = keep(
                hit, rows, t_lo, tf, face, last, scale, u, v
            )
            exact = face < n_exact
            if exact.any():  # the nearest face is a real triangle: this ray is done
                r, f, te, ue, ve = keep(exact, rows, face, t_lo + tf, u, v)
                t = self._refine(f, take(o, r), take(d, r), te)
                better = t < h.t[r]
                r, t, f, ue, ve = keep(better, r, t, f, ue, ve)
                h.t[r] = t
                h.kind[r] = TRIANGLE
                h.idx[r] = f
                h.u[r] = ue
                h.v[r] = ve
                rows, t_lo, tf, face, last, scale = keep(~exact, rows, t_lo, tf, face, last, scale)
            g = self.hull_owner[face - n_exact]
            t_face = t_lo + tf
            t, part = self._test_hulls(rows, g, o, d, t_face)
            took = self._take(h, rows, g, t)
            if part is not None:
                self._take_partners(h, rows, part)
            t_lo = t_lo + tf + RESTART * scale * np.where(face == last, 64, 1)
            # an isolated hull holds no other surface: its primitive's hit is final
            more = ~(took & self.isolated[g]) & (t_lo < h.t[rows])
            rows, t_lo, last = keep(more, rows, t_lo, face)
            walked[rows] = True
        else:
            self.counters.hull_step_limit += rows.size
        self._recheck(h, o, d, walked)
        return h

    def _recheck(self, h: Hits, o: np.ndarray, d: np.ndarray, walked: np.ndarray) -> None:
        """Hulls the walk may have stepped into unseen. The step past a crossed face jumps any
        other hull face within it too (two hulls meeting there), and the ray goes on inside that
        hull; if its best hit comes before that hull's exit face, the hull's primitive is never
        tested (seen: 3 pixels in 9,216 of tree_s11, where branches meet). Such a hull holds
        the hit point, so it is on the hit surface's neighbour list: for rays whose walk stepped
        at least once, those whose ball holds the hit point are tested now. (Not for hits on
        planes and non-convex polygons, which have no list.)"""
        a, s = self.n_analytic, self.n_spheres
        kind = h.kind
        rows = np.flatnonzero(walked & ((kind == TRIANGLE) | (kind == SPHERE) | (kind == CONE)))
        if rows.size == 0:
            return
        k, i = kind.take(rows), h.idx.take(rows)
        own = np.where(k == TRIANGLE, a + i, np.where(k == CONE, s + i, i))
        j, e = csr_entries(self.nbr_start, own)
        r, p = rows.take(j), self.nbr.take(e)
        r, p = keep(p != own.take(j), r, p)
        if r.size == 0:
            return
        w = take(o, r) + h.t.take(r)[:, None] * take(d, r) - take(self.ball_c, p)
        r, p = keep(dot(w, w) <= self.ball_r.take(p) ** 2, r, p)
        if r.size == 0:
            return
        self.counters.recheck_tests += r.size
        t = self.test(p, take(o, r), take(d, r))
        r, t, p = nearest_per_row(r, t, p)
        self._take(h, r, p, t)

    # -- occlusion ---------------------------------------------------------------------------
    def occluded(
        self,
        o: np.ndarray,
        d: np.ndarray,
        dist: np.ndarray,
        origin: np.ndarray,
        outward: np.ndarray | None = None,
        light: np.ndarray | None = None,
    ) -> np.ndarray:
        """True where anything lies on o + t·d for 0 < t < dist (shadow rays); origin and
        outward as for closest; light (n,): the light each segment ends at (the hulls holding it
        are tested up front)."""
        n = len(o)
        if self.record is not None:
            self.record.append(("occluded", o.astype(np.float32), d.astype(np.float32),
                                dist.astype(np.float32)))  # fmt: skip
        blocked = np.zeros(n, bool)
        for j in range(len(self.plane_point)):
            blocked |= plane.intersect(self.plane_point[j], self.plane_normal[j], o, d) < dist
        if self.n_analytic:
            r, p = self._upfront(o, origin, outward)
            for j, hulls in enumerate(self.light_hulls if light is not None else ()):
                if hulls.size:  # a segment ending inside a hull crosses none of its faces
                    ends = np.flatnonzero(light == j)
                    r = np.concatenate([r, np.repeat(ends, hulls.size)])
                    p = np.concatenate([p, np.tile(hulls, ends.size)])
            r, p = keep(~blocked[r], r, p)
            if r.size:
                self.counters.upfront_tests += r.size
                blocked[r[self.test(p, take(o, r), take(d, r)) < dist[r]]] = True
        if self.embree is None:
            return blocked
        rows = np.flatnonzero(~blocked)
        if len(self.hull_owner) == 0:  # triangles only: Embree's any-hit query answers
            blocked[rows] = self.embree.occluded(take(o, rows), take(d, rows), dist[rows],
                                                 self.counters)  # fmt: skip
            return blocked
        n_exact = self.n_exact
        t_lo = self._start(o, d, origin, outward, rows)
        if t_lo.any():
            rows, t_lo = keep(t_lo < dist[rows], rows, t_lo)
        last = np.full(rows.size, -1, np.int32)
        for _ in range(MAX_HULL_STEPS):
            if rows.size == 0:
                return blocked
            orow, drow, dr = take(o, rows), take(d, rows), dist[rows]
            oo = orow + t_lo[:, None] * drow
            tf, face, _, _ = self.embree.intersect(oo, drow, dr - t_lo, self.counters)
            scale = np.maximum(1.0, max_abs(oo))
            rows, t_lo, tf, face, last, scale, orow, drow, dr = keep(
                face >= 0, rows, t_lo, tf, face, last, scale, orow, drow, dr
            )
            hull = face >= n_exact
            blocked[rows[~hull]] = True
            rows, t_lo, tf, face, last, scale, orow, drow, dr = keep(
                hull, rows, t_lo, tf, face, last, scale, orow, drow, dr
            )
            g = self.hull_owner[face - n_exact]
            t_face = t_lo + tf
            t, part = self._test_hulls(rows, g, o, d, t_face)
            inside = t < dr
            if part is not None:
                r, _, t_p = part[:3]
                inside[r[t_p < dr[r]]] = True
            blocked[rows[inside]] = True
            t_lo = t_lo + tf + RESTART * scale * np.where(face == last, 64, 1)
            rows, t_lo, last = keep(~inside & (t_lo < dr), rows, t_lo, face)
        self.counters.hull_step_limit += rows.size
        return blocked
