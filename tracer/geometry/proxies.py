"""Closed triangle hulls that strictly contain analytic primitives, for Embree culling.

Embree (float32) finds the nearest hull face along a ray; the primitive it belongs to is then
intersected exactly in float64. A hull must contain its primitive even after float32 rounding,
hence the small inflation.
"""

from __future__ import annotations

import numpy as np

INFLATE = 1e-4  # relative growth of every hull, far above float32's 6e-8 rounding
SPHERE_SUBDIVISIONS = None  # icosphere level of sphere hulls (0 → 20 faces, 1 → 80); None: auto
AUTO_FINE_MAX = 2000  # auto: 80-face hulls up to this many spheres, 20-face ones beyond
# 80 faces hug a sphere closer (fewer re-traces, more hulls isolated: 600 spheres, 1.13 Embree
# calls per ray against 1.39 with 20 faces); past a few thousand spheres the 4x larger BVH
# build costs more than that saves at SPD's 512x512 (balls_s4: 7,381 spheres).
CONE_SIDES = 6  # prism sides of cone hulls: 20 faces. More sides hug closer but cost more to
# build than they save (512x512 spp 1, 2 workers: 12 -> 8 sides, rings_s7 3.82 -> 3.74 s and
# tree_s11 0.95 -> 0.89 s; 8 -> 6 sides, rings 4.02 -> 4.02-4.09 s and tree 0.91 -> 0.86 s)


def icosphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    """(vertices on the unit sphere, faces) of an icosahedron whose faces are split in four
    `subdivisions` times (20 · 4^s faces), midpoints pushed out to the sphere. Written here
    rather than imported from trimesh: that import costs ~75 ms of every render's start-up."""
    g = (1.0 + 5.0**0.5) / 2.0
    v = np.array([[-1, g, 0], [1, g, 0], [-1, -g, 0], [1, -g, 0], [0, -1, g], [0, 1, g],
                  [0, -1, -g], [0, 1, -g], [g, 0, -1], [g, 0, 1], [-g, 0, -1], [-g, 0, 1]],
                 dtype=np.float64)  # fmt: skip
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9],
                  [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2],
                  [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10],
                  [8, 6, 7], [9, 8, 1]], dtype=np.int64)  # fmt: skip
    v /= np.linalg.norm(v, axis=1)[:, None]
    for _ in range(subdivisions):
        edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        uniq, inv = np.unique(edges, axis=0, return_inverse=True)
        mid = v[uniq[:, 0]] + v[uniq[:, 1]]
        mid /= np.linalg.norm(mid, axis=1)[:, None]
        m = len(v) + inv.reshape(3, -1)  # midpoints of edges 01, 12, 20 of each face
        a, b, c = f[:, 0], f[:, 1], f[:, 2]
        f = np.concatenate([np.stack([a, m[0], m[2]], 1), np.stack([b, m[1], m[0]], 1),
                            np.stack([c, m[2], m[1]], 1), m.T])  # fmt: skip
        v = np.concatenate([v, mid])
    return v, f


def _unit_hull(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    """An icosphere scaled so its faces lie outside the unit sphere (insphere radius 1)."""
    v, f = icosphere(subdivisions)
    tri = v[f]
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    inradius = np.abs((tri[:, 0] * nrm).sum(axis=1)).min()
    return v / inradius, f


def sphere_hulls(center: np.ndarray, radius: np.ndarray, subdivisions: int | None = None):
    """(vertices (k·nv, 3), faces (k·nf, 3), owner (k·nf,)) for k spheres."""
    if subdivisions is None:
        subdivisions = SPHERE_SUBDIVISIONS
    if subdivisions is None:
        subdivisions = 1 if len(radius) <= AUTO_FINE_MAX else 0
    uv, uf = _unit_hull(subdivisions)
    k = center.shape[0]
    r = radius * (1.0 + INFLATE) + INFLATE * 1e-2
    verts = center[:, None, :] + r[:, None, None] * uv[None, :, :]
    faces = uf[None, :, :] + (np.arange(k) * len(uv))[:, None, None]
    owner = np.repeat(np.arange(k), len(uf))
    return verts.reshape(-1, 3), faces.reshape(-1, 3), owner


def cone_hulls(base, axis, height, r0, r1, sides: int | None = None):
    """Capped prisms of `sides` faces around each cone, lengthened and widened a little."""
    sides = CONE_SIDES if sides is None else sides
    k = base.shape[0]
    helper = np.where(np.abs(axis[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1, axis=1)[:, None]
    e2 = np.cross(axis, e1)
    ang = 2.0 * np.pi * np.arange(sides) / sides
    grow = (1.0 + INFLATE) / np.cos(np.pi / sides)
    pad = INFLATE * (height + np.maximum(r0, r1)) + 1e-6
    ring = np.cos(ang)[None, :, None] * e1[:, None, :] + np.sin(ang)[None, :, None] * e2[:, None, :]
    b = base - pad[:, None] * axis
    a = base + (height + pad)[:, None] * axis
    rb = (np.maximum(r0, 0.0) * grow + pad)[:, None, None]
    ra = (np.maximum(r1, 0.0) * grow + pad)[:, None, None]
    verts = np.concatenate([b[:, None] + rb * ring, a[:, None] + ra * ring], axis=1)
    i = np.arange(sides)
    j = (i + 1) % sides
    side = np.concatenate([np.stack([i, j, j + sides], 1), np.stack([i, j + sides, i + sides], 1)])
    cap0 = np.stack([np.zeros(sides - 2, int), i[1:-1], i[2:]], 1)
    cap1 = cap0 + sides
    uf = np.concatenate([side, cap0, cap1])
    faces = uf[None] + (np.arange(k) * 2 * sides)[:, None, None]
    owner = np.repeat(np.arange(k), len(uf))
    return verts.reshape(-1, 3), faces.reshape(-1, 3), owner


def polygon_hulls(polys: list[np.ndarray], normals: np.ndarray):
    """Flat in-plane bounding rectangles (2 triangles each) of non-convex polygons."""
    verts, faces, owner = [], [], []
    for i, (p, n) in enumerate(zip(polys, normals, strict=True)):
        e1 = p[1] - p[0]
        e1 = e1 / np.linalg.norm(e1)
        e2 = np.cross(n, e1)
        a, b = (p - p[0]) @ e1, (p - p[0]) @ e2
        pad = INFLATE * max(np.ptp(a), np.ptp(b)) + 1e-6
        lo_a, hi_a, lo_b, hi_b = a.min() - pad, a.max() + pad, b.min() - pad, b.max() + pad
        corners = [p[0] + x * e1 + y * e2 for x, y in ((lo_a, lo_b), (hi_a, lo_b), (hi_a, hi_b),
                                                        (lo_a, hi_b))]  # fmt: skip
        base = 4 * i
        verts.extend(corners)
        faces.extend([(base, base + 1, base + 2), (base, base + 2, base + 3)])
        owner.extend([i, i])
    return (
        np.array(verts, dtype=np.float64).reshape(-1, 3),
        np.array(faces, dtype=np.int64).reshape(-1, 3),
        np.array(owner, dtype=np.int64),
    )
