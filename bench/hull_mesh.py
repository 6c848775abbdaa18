"""Triangle hulls of a scene's analytic primitives, for the Embree floor's scene (bench/floor.py).

The floor replays the tracer's rays through one plain embreex triangle scene: the exact
triangles, plus a closed triangle hull around each analytic primitive, i.e. what a renderer
that gave Embree triangles only would have to traverse. The hulls are the ones the tracer's old
numpy hits stage culled with (tracer/geometry/proxies.py before issue 11, in git history): an
icosphere of 80 faces around each sphere, a capped prism of 6 sides around each cone, a flat
bounding rectangle around each non-convex polygon, each grown by INFLATE so that it contains its
primitive even after float32 rounding. Planes (infinite) have none: they are not Embree's work.
"""

from __future__ import annotations

import numpy as np

INFLATE = 1e-4  # relative growth of every hull, far above float32's 6e-8 rounding
SPHERE_SUBDIVISIONS = 1  # icosphere level of sphere hulls: 0 -> 20 faces, 1 -> 80
CONE_SIDES = 6  # prism sides of cone hulls: 2 * 6 side faces + 2 * 4 cap faces = 20


def icosphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    """(vertices on the unit sphere, faces) of an icosahedron whose faces are split in four
    `subdivisions` times (20 * 4**subdivisions faces), midpoints pushed out to the sphere."""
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


def sphere_hulls(center: np.ndarray, radius: np.ndarray, subdivisions: int = SPHERE_SUBDIVISIONS):
    """(vertices (k*nv, 3), faces (k*nf, 3)) of icospheres scaled so that every face lies
    outside its sphere (insphere radius = the sphere's, grown by INFLATE)."""
    uv, uf = icosphere(subdivisions)
    tri = uv[uf]
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    uv = uv / np.abs((tri[:, 0] * nrm).sum(axis=1)).min()  # insphere radius 1
    k = len(radius)
    r = radius * (1.0 + INFLATE) + INFLATE * 1e-2
    verts = center[:, None, :] + r[:, None, None] * uv[None, :, :]
    faces = uf[None, :, :] + (np.arange(k) * len(uv))[:, None, None]
    return verts.reshape(-1, 3), faces.reshape(-1, 3)


def cone_hulls(base, axis, height, r0, r1, sides: int = CONE_SIDES):
    """Capped prisms (frusta) of `sides` faces around each cone, lengthened and widened a
    little: (vertices (k*2*sides, 3), faces (k*(4*sides-4), 3))."""
    k = len(height)
    helper = np.where(np.abs(axis[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1, axis=1)[:, None]
    e2 = np.cross(axis, e1)
    ang = 2.0 * np.pi * np.arange(sides) / sides
    grow = (1.0 + INFLATE) / np.cos(np.pi / sides)  # the polygon's inradius covers the circle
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
    uf = np.concatenate([side, cap0, cap0 + sides])
    faces = uf[None] + (np.arange(k) * 2 * sides)[:, None, None]
    return verts.reshape(-1, 3), faces.reshape(-1, 3)


def polygon_hulls(polys: list[np.ndarray], normals: np.ndarray):
    """Flat in-plane bounding rectangles (2 triangles each) of non-convex polygons, each given
    as its (m, 3) vertices with its unit normal: (vertices (4k, 3), faces (2k, 3))."""
    verts, faces = [], []
    for i, (p, n) in enumerate(zip(polys, normals, strict=True)):
        e1 = p[1] - p[0]
        e1 = e1 / np.linalg.norm(e1)
        e2 = np.cross(n, e1)
        a, b = (p - p[0]) @ e1, (p - p[0]) @ e2
        pad = INFLATE * max(np.ptp(a), np.ptp(b)) + 1e-6
        lo_a, hi_a, lo_b, hi_b = a.min() - pad, a.max() + pad, b.min() - pad, b.max() + pad
        corners = ((lo_a, lo_b), (hi_a, lo_b), (hi_a, hi_b), (lo_a, hi_b))
        verts.extend(p[0] + x * e1 + y * e2 for x, y in corners)
        faces.extend([(4 * i, 4 * i + 1, 4 * i + 2), (4 * i, 4 * i + 2, 4 * i + 3)])
    return np.array(verts, np.float64).reshape(-1, 3), np.array(faces, np.int64).reshape(-1, 3)


def floor_mesh(prims) -> tuple[np.ndarray, np.ndarray, dict[str, int]]:
    """One triangle mesh of a World's primitives (tracer/hits.py's Primitives, normalised
    space): float32 vertices, int32 faces, and the face count of each part (exact triangles,
    then the hulls of spheres, cones and non-convex polygons, in that order)."""
    parts = {"exact": (prims.tri_corners.reshape(-1, 3),
                       np.arange(3 * prims.n_triangles).reshape(-1, 3))}  # fmt: skip
    if prims.n_spheres:
        parts["sphere hulls"] = sphere_hulls(prims.sph_center, prims.sph_radius)
    if prims.n_cones:
        r1 = prims.cone_r0 + prims.cone_slope * prims.cone_height
        parts["cone hulls"] = cone_hulls(
            prims.cone_base, prims.cone_axis, prims.cone_height, prims.cone_r0, r1
        )
    if prims.poly_vertices:
        parts["polygon hulls"] = polygon_hulls(prims.poly_vertices, prims.polys.normal)
    verts, faces, base = [], [], 0
    for v, f in parts.values():
        verts.append(v)
        faces.append(f + base)
        base += len(v)
    vertices = np.ascontiguousarray(np.concatenate(verts), np.float32)
    return (
        vertices,
        np.ascontiguousarray(np.concatenate(faces), np.int32),
        {name: len(f) for name, (_, f) in parts.items()},
    )
