"""Polygons: planar, convex or not; the inside test is the seeds' crossing count.

Each polygon is projected on the plane that drops its normal's dominant coordinate; a point is
inside when a ray from it along +u' crosses the polygon's edges an odd number of times. A vertex on
the ray counts as above it (v' >= 0), so a ray through a vertex or along an edge is counted once.
Edges of all polygons live in one flat (CSR) table so the test runs over (ray, edge) pairs at once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_DROP = {0: (1, 2), 1: (2, 0), 2: (0, 1)}  # kept (u, v) axes for each dropped axis


def newell_normal(verts: np.ndarray) -> np.ndarray:
    """Unnormalised area normal of a planar polygon (Newell's method), (3,)."""
    verts = verts - verts.mean(axis=0)  # centred: no cancellation far from the origin
    nxt = np.roll(verts, -1, axis=0)
    return np.cross(verts, nxt).sum(axis=0) / 2.0


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products along the last axis (np.cross is slow on many small arrays)."""
    return np.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        axis=-1,
    )


def newell_normals(batch: np.ndarray) -> np.ndarray:
    """newell_normal of k polygons of m vertices each, batch (k, m, 3) → (k, 3)."""
    c = batch - batch.mean(axis=1, keepdims=True)
    return _cross(c, np.roll(c, -1, axis=1)).sum(axis=1) / 2.0


def convex_mask(batch: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """True for each of k polygons whose turns all have one sign about its normal (collinear
    runs allowed); k polygons of m vertices, batch (k, m, 3), normals (k, 3) → (k,) bool."""
    e = np.roll(batch, -1, axis=1) - batch
    turns = (_cross(e, np.roll(e, -1, axis=1)) * normals[:, None, :]).sum(axis=2)
    tol = 1e-12 * np.abs(turns).max(axis=1, keepdims=True)
    return (turns >= -tol).all(axis=1) | (turns <= tol).all(axis=1)


def crossing_inside(pu, pv, ua, va, ub, vb, owner, count: int) -> np.ndarray:
    """The seeds' crossing test over edge rows.

    Edge row k goes from (ua, va) to (ub, vb), in the 2-D projection, and belongs to test
    owner[k] in [0, count); (pu, pv) is that test's point (already gathered per edge row).
    Returns a (count,) bool: an odd number of crossings of the +u' axis.
    """
    ua = ua - pu
    ub = ub - pu
    va = va - pv
    vb = vb - pv
    sa = va >= 0.0
    sb = vb >= 0.0
    straddle = sa != sb
    both_right = (ua > 0.0) & (ub > 0.0)
    one_right = (ua > 0.0) | (ub > 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        u_cross = ua - va * (ub - ua) / (vb - va)
    crosses = straddle & (both_right | (one_right & (u_cross > 0.0)))
    return (np.bincount(owner, weights=crosses, minlength=count).astype(np.int64) & 1) == 1


@dataclass
class Polygons:
    """A set of polygons: plane, projection axes and the flat edge table."""

    normal: np.ndarray  # (p, 3) unit flat normal
    point: np.ndarray  # (p, 3) first vertex
    axes: np.ndarray  # (p, 2) kept coordinate indices (u, v)
    edge_start: np.ndarray  # (p,) first edge row
    edge_count: np.ndarray  # (p,) number of edges (= vertices)
    ua: np.ndarray  # (e,) edge start u
    va: np.ndarray
    ub: np.ndarray  # (e,) edge end u
    vb: np.ndarray
    # slabs: each polygon's v range cut into n bands; an edge is listed in every band its closed
    # v interval meets. Only edges whose interval holds the point's v can cross its +u' ray
    # (the others have both ends on one side), so testing the point's band's edges counts the
    # same crossings as testing all edges: a 144-gon costs ~10 edge tests, not 144.
    slab_v0: np.ndarray = None  # (p,) lowest v
    slab_h: np.ndarray = None  # (p,) band height
    slab_n: np.ndarray = None  # (p,) number of bands
    slab_base: np.ndarray = None  # (p,) first band's global index
    slab_start: np.ndarray = None  # (bands + 1,) CSR into slab_edge
    slab_edge: np.ndarray = None  # edge rows, band by band

    def __post_init__(self) -> None:
        n = len(self.edge_count)
        if self.slab_start is not None:
            return
        lo_v, hi_v = np.minimum(self.va, self.vb), np.maximum(self.va, self.vb)
        owner = np.repeat(np.arange(n), self.edge_count)
        v0 = np.full(n, np.inf)
        v1 = np.full(n, -np.inf)
        np.minimum.at(v0, owner, lo_v)
        np.maximum.at(v1, owner, hi_v)
        bands = np.clip(self.edge_count // 4, 1, 64)
        h = (v1 - v0) / bands
        h = np.where(h > 0.0, h, 1.0)
        s0 = self._band(lo_v, v0[owner], h[owner], bands[owner])
        s1 = self._band(hi_v, v0[owner], h[owner], bands[owner])
        base = np.cumsum(bands) - bands
        span = s1 - s0 + 1
        edge = np.repeat(np.arange(len(owner)), span)
        band = base[owner[edge]] + s0[edge] + (np.arange(edge.size) - np.repeat(
            np.cumsum(span) - span, span))  # fmt: skip
        order = np.argsort(band, kind="stable")
        start = np.zeros(int(bands.sum()) + 1, np.int64)
        np.add.at(start, band + 1, 1)
        self.slab_v0, self.slab_h, self.slab_n, self.slab_base = v0, h, bands, base
        self.slab_start, self.slab_edge = np.cumsum(start), edge[order]

    @staticmethod
    def _band(v, v0, h, n):
        """Band of each v (monotone in v: the same formula for edges and query points)."""
        return np.clip(np.floor((v - v0) / h), 0, n - 1).astype(np.int64)

    @classmethod
    def build(cls, polys: list[np.ndarray]) -> Polygons:
        normals, points, axes, starts, counts = [], [], [], [], []
        ua, va, ub, vb = [], [], [], []
        row = 0
        for verts in polys:
            nrm = newell_normal(verts)
            nrm = nrm / np.linalg.norm(nrm)
            drop = int(np.argmax(np.abs(nrm)))
            iu, iv = _DROP[drop]
            nxt = np.roll(verts, -1, axis=0)
            ua.append(verts[:, iu])
            va.append(verts[:, iv])
            ub.append(nxt[:, iu])
            vb.append(nxt[:, iv])
            normals.append(nrm)
            points.append(verts[0])
            axes.append((iu, iv))
            starts.append(row)
            counts.append(len(verts))
            row += len(verts)
        cat = (lambda a: np.concatenate(a)) if polys else (lambda a: np.zeros(0))
        return cls(
            np.array(normals).reshape(-1, 3),
            np.array(points).reshape(-1, 3),
            np.array(axes, dtype=np.int64).reshape(-1, 2),
            np.array(starts, dtype=np.int64),
            np.array(counts, dtype=np.int64),
            cat(ua),
            cat(va),
            cat(ub),
            cat(vb),
        )

    def intersect(self, idx: np.ndarray, o: np.ndarray, d: np.ndarray, tmin: float = 0.0):
        """t > tmin where ray k meets polygon idx[k] inside its boundary; inf otherwise."""
        k = idx.size
        nrm = self.normal[idx]
        denom = d[:, 0] * nrm[:, 0] + d[:, 1] * nrm[:, 1] + d[:, 2] * nrm[:, 2]
        w = self.point[idx] - o
        num = w[:, 0] * nrm[:, 0] + w[:, 1] * nrm[:, 1] + w[:, 2] * nrm[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = num / denom
        ok = (denom != 0.0) & (t > tmin) & np.isfinite(t)
        p = o + np.where(ok, t, 0.0)[:, None] * d
        rows = np.arange(k)
        ax = self.axes[idx]
        pu = p[rows, ax[:, 0]]
        pv = p[rows, ax[:, 1]]
        band = self.slab_base[idx] + self._band(pv, self.slab_v0[idx], self.slab_h[idx],
                                                self.slab_n[idx])  # fmt: skip
        counts = self.slab_start[band + 1] - self.slab_start[band]
        owner = np.repeat(rows, counts)
        first = np.repeat(self.slab_start[band] - np.cumsum(counts) + counts, counts)
        edge = self.slab_edge[first + np.arange(owner.size)]
        inside = crossing_inside(
            pu[owner], pv[owner], self.ua[edge], self.va[edge], self.ub[edge], self.vb[edge],
            owner, k,
        )  # fmt: skip
        return np.where(ok & inside, t, np.inf)
