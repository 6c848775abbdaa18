"""Acceleration: one Embree (float32 BVH) scene over real triangles and hulls of analytic shapes.

- Real triangles (triangle sets, meshes, fans of convex polygons): Embree's hit is the answer; t
  is refined in float64 on the hit triangle's plane.
- Hulls: closed triangle hulls around spheres and cones, flat rectangles around non-convex
  polygons. A hull hit only says "test this primitive": it is tested exactly in float64 and the ray
  is traced on past the hull face until no face is left before the best hit (a bounded loop).
  Every primitive a ray meets has a hull face in front of the hit unless the ray starts inside the
  hull; those primitives (the hull neighbours of the primitive the ray leaves from, and the hulls
  holding the eye) are tested up front. The step past a crossed face (RESTART) can jump a second
  face lying within it: a coplanar surface of a non-convex polygon (its "partners", tested with
  it), or another hull's face, after which the ray is inside that hull untested (so after the
  walk, the hit surface's neighbours holding the hit point are tested). So the walk is exact, not
  a heuristic. A hull that overlaps no other hull and no triangle ("isolated") holds no other
  surface, so a hit on its primitive ends the walk without a second Embree call.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

MAX_HULL_STEPS = 64  # bound on hull faces crossed by one ray in one query
RESTART = 1e-6  # step past a crossed hull face, relative to max(1, |origin|)
F32_MAX = np.float32(3.0e38)


@dataclass
class Counters:
    """Work done by one tracer, added up across calls (plain ints and floats)."""

    embree_rays: int = 0  # rays handed to Embree (hull restarts included)
    embree_s: float = 0.0  # seconds inside Embree calls (native: kernel calls, fused shading too)
    hull_tests: int = 0  # exact primitive tests triggered by hull hits and neighbours
    upfront_tests: int = 0  # of which: hulls that may hold the ray's origin
    recheck_tests: int = 0  # and hulls that may hold the hit point (Geometry._recheck)
    hull_step_limit: int = 0  # rays that hit MAX_HULL_STEPS (should stay 0)

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def face_rows(faces: np.ndarray) -> np.ndarray:
    """The faces as a 1-D object array of (i, j, k) tuples, for embreex's TriangleMesh.

    TriangleMesh copies indices with ``faces[i][j]`` on an untyped array: on an (n, 3) int32
    array each ``faces[i]`` makes a view (~1.3 us a face: 0.34 s for tree_s11's 262k hull faces);
    on tuples it is a plain item lookup (0.24 s including this conversion). Same indices, same
    BVH (tests/test_formulas.py compares the hits)."""
    rows = np.empty(len(faces), dtype=object)
    rows[:] = list(zip(*faces.T.tolist(), strict=True)) if len(faces) else []
    return rows


class EmbreeMesh:
    """One Embree scene holding one triangle mesh, with float32 batched queries."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        self.scene = rtcore_scene.EmbreeScene()
        self.vertices = np.ascontiguousarray(vertices, dtype=np.float32)  # (nv, 3)
        self.faces = np.ascontiguousarray(faces, dtype=np.int32)  # (nf, 3)
        self._mesh = TriangleMesh(self.scene, self.vertices, face_rows(self.faces))
        self.n_faces = len(faces)

    def commit(self) -> None:
        """Build the BVH (embreex commits on the first query): trace one ray."""
        one = np.zeros((1, 3), np.float32)
        self.scene.run(one, one + np.float32([0, 0, 1]), dists=np.ones(1, np.float32))

    def intersect(self, o: np.ndarray, d: np.ndarray, tfar: np.ndarray, c: Counters):
        """Nearest face within (0, tfar): (t float32, face id int32 or −1, u, v)."""
        o32 = o.astype(np.float32)
        d32 = d.astype(np.float32)
        tf = np.minimum(tfar, F32_MAX).astype(np.float32)
        start = time.perf_counter()
        res = self.scene.run(o32, d32, dists=tf, output=1)
        c.embree_s += time.perf_counter() - start
        c.embree_rays += len(o)
        return res["tfar"], res["primID"], res["u"], res["v"]

    def occluded(self, o: np.ndarray, d: np.ndarray, tfar: np.ndarray, c: Counters):
        """True where any face lies within (0, tfar)."""
        o32 = o.astype(np.float32)
        d32 = d.astype(np.float32)
        tf = np.minimum(tfar, F32_MAX).astype(np.float32)
        start = time.perf_counter()
        res = self.scene.run(o32, d32, dists=tf, query="OCCLUDED")
        c.embree_s += time.perf_counter() - start
        c.embree_rays += len(o)
        return res >= 0


def _pairs_after(count: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For sorted positions k with count[k] followers to pair with: (k, k + 1 + m) pairs."""
    first = np.repeat(np.arange(len(count)), count)
    offs = np.arange(first.size) - np.repeat(np.cumsum(count) - count, count)
    return first, first + 1 + offs


def overlap_pairs(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All (i, j), i != j, whose boxes [lo, hi] overlap (both orders).

    Candidates come from a uniform grid (cell = twice the median box size): every box is
    listed in each cell it touches, pairs are formed within cells, deduplicated and tested
    exactly. Boxes spanning many cells are few; they are tested against every box."""
    n = len(lo)
    if n < 2:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    ext = (hi - lo).max(axis=1)
    cell = max(float(np.median(ext)) * 2.0, 1e-300)
    c0 = np.floor((lo - lo.min(axis=0)) / cell).astype(np.int64)
    c1 = np.floor((hi - lo.min(axis=0)) / cell).astype(np.int64)
    span = c1 - c0 + 1
    ncell = span.prod(axis=1)
    big = ncell > 64
    small = np.flatnonzero(~big)
    # (cell key, box) for every cell of every small box
    reps = ncell[small]
    box = np.repeat(small, reps)
    k = np.arange(box.size) - np.repeat(np.cumsum(reps) - reps, reps)
    sp = span[box]
    cx = c0[box, 0] + k % sp[:, 0]
    cy = c0[box, 1] + (k // sp[:, 0]) % sp[:, 1]
    cz = c0[box, 2] + k // (sp[:, 0] * sp[:, 1])
    dims = c1.max(axis=0) + 1
    key = (cx * dims[1] + cy) * dims[2] + cz
    order = np.lexsort((box, key))
    key, box = key[order], box[order]
    group_end = np.searchsorted(key, key, side="right")
    a, b = _pairs_after(group_end - np.arange(key.size) - 1)
    i, j = box[a], box[b]
    bigs = np.flatnonzero(big)
    for part in np.array_split(bigs, -(-bigs.size * n // 4_000_000)) if bigs.size else ():
        # boxes spanning many cells: tested against every box directly, in bounded chunks
        hit = ((lo[part, None] <= hi[None]) & (lo[None] <= hi[part, None])).all(axis=2)
        a, b = np.nonzero(hit)
        i = np.concatenate([i, part[a]])
        j = np.concatenate([j, b])
    i, j = np.minimum(i, j), np.maximum(i, j)
    keep = i != j
    code = np.sort(i[keep] * n + j[keep])  # sort-based dedupe: np.unique hashes, ~10x slower
    code = code[np.r_[True, code[1:] != code[:-1]]] if code.size else code
    i, j = code // n, code % n
    ok = ((lo[i] <= hi[j]) & (lo[j] <= hi[i])).all(axis=1)
    i, j = i[ok], j[ok]
    return np.concatenate([i, j]), np.concatenate([j, i])


def neighbour_table(
    lo: np.ndarray,
    hi: np.ndarray,
    volumetric: np.ndarray,
    ball_c: np.ndarray,
    ball_r: np.ndarray,
    shell: np.ndarray,
):
    """CSR of hull neighbours (self included) for volumetric primitives; flat ones get none.

    j is a neighbour of i when j's hull may hold a point of i's surface (where rays leaving i
    start): boxes overlap, and j's bounding ball (ball_c, ball_r) meets i's surface — for a
    sphere i (shell[i] = its radius) the shell |x − c_i| = r_i, otherwise i's own ball."""
    n = len(lo)
    i, j = overlap_pairs(lo, hi)
    keep = volumetric[i] & volumetric[j]
    i, j = i[keep], j[keep]
    dist = np.linalg.norm(ball_c[i] - ball_c[j], axis=1)
    slack = 1e-6 + 1e-6 * (ball_r[i] + ball_r[j])
    sph = shell[i] > 0.0
    meets = np.where(
        sph,
        np.abs(dist - shell[i]) <= ball_r[j] + slack,
        dist <= ball_r[i] + ball_r[j] + slack,
    )
    i, j = i[meets], j[meets]
    selves = np.flatnonzero(volumetric)
    i = np.concatenate([selves, i])
    j = np.concatenate([selves, j])
    order = np.lexsort((j, i))
    i, j = i[order], j[order]
    start = np.zeros(n + 1, dtype=np.int64)
    np.add.at(start, i + 1, 1)
    return np.cumsum(start), j.astype(np.int64)


def ball_triangle_pairs(
    centre: np.ndarray, radius: np.ndarray, tlo: np.ndarray, thi: np.ndarray,
    chunk: int = 4_000_000,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Every (ball, triangle) whose ball meets the triangle's bounding box [tlo, thi]. Sort and
    sweep on x, in chunks of candidate pairs so memory stays bounded."""
    k = len(centre)
    if len(tlo) == 0 or k == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    lo, hi = centre - radius[:, None], centre + radius[:, None]
    order = np.argsort(tlo[:, 0], kind="stable")
    txs = tlo[order, 0]
    wmax = float((thi[:, 0] - tlo[:, 0]).max())
    a = np.searchsorted(txs, lo[:, 0] - wmax, side="left")
    cnt = np.searchsorted(txs, hi[:, 0], side="right") - a
    balls, tris = [], []
    live = np.flatnonzero(cnt > 0)
    bounds = np.searchsorted(np.cumsum(cnt[live]), np.arange(chunk, cnt.sum() + chunk, chunk))
    start = 0
    for stop in np.unique(np.r_[bounds + 1, len(live)]):
        part = live[start:stop]
        start = stop
        if part.size == 0:
            continue
        c = cnt[part]
        ball = np.repeat(part, c)
        tri = order[np.repeat(a[part] - np.cumsum(c) + c, c) + np.arange(ball.size)]
        gap = np.maximum(np.maximum(tlo[tri] - centre[ball], centre[ball] - thi[tri]), 0.0)
        near = (gap * gap).sum(axis=1) <= (radius[ball] * (1 + 1e-9)) ** 2
        balls.append(ball[near])
        tris.append(tri[near])
    if not balls:  # no ball reaches any triangle's box
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(balls), np.concatenate(tris)


def csr_entries(start: np.ndarray, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(k, e): for each keys[k] every entry index e of its CSR row (start, as csr returns),
    k repeated once per entry."""
    cnt = start[keys + 1] - start[keys]
    k = np.repeat(np.arange(len(keys)), cnt)
    e = np.repeat(start[keys] - np.cumsum(cnt) + cnt, cnt) + np.arange(k.size)
    return k, e


def csr(rows: np.ndarray, cols: np.ndarray, n_rows: int) -> tuple[np.ndarray, np.ndarray]:
    """(start (n_rows + 1,), cols sorted by row) for the pairs (rows, cols)."""
    order = np.lexsort((cols, rows))
    start = np.zeros(n_rows + 1, dtype=np.int64)
    np.add.at(start, rows + 1, 1)
    return np.cumsum(start), cols[order].astype(np.int64)
