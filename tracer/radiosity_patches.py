"""Radiosity patches: every surface of a World cut into flat polygons of about the patch size.

All in the World's normalised space, from its `Primitives` (so a patch names the primitive it
lies on, for the visibility rays' origin ids, tracer/hits.py). A patch is a flat polygon of up to
four vertices (a triangle repeats its last one), with the point its irradiance is computed at
(`centre`, on the true surface), the surface's geometric normal there (the convention of
tracer/surfaces.py: outward for spheres and cones, the winding normal for triangles and polygons,
the given normal for planes), its area and material.

- spheres: geodesic, the icosahedron's 20 faces cut into f² triangles each (f = ceil(0.79 r / s):
  triangles of about s² each) with their vertices on the sphere, a closed convex polyhedron;
- cones: rings along the axis, each cut into the same number of quads;
- triangles (inline, meshes, and convex polygons, which the World holds as triangle fans): a
  barycentric grid of m² sub-triangles, m = ceil(max(√area, longest edge / 3) / s); triangles
  smaller than the patch size are one patch each;
- non-convex polygons: the squares of a grid of side s in the polygon's plane whose centres lie
  inside (the crossing test), whole (a square at the outline overhangs it a little);
- planes (infinite): the same squares over the plane's part inside the scene's bounding cube grown
  by PLANE_MARGIN of its half-size on every side; beyond it a plane has no patches and its points
  take the nearest patches' light (tracer/radiosity.py's gather).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .hits import Primitives
from .vec import dot, normalize

PLANE_MARGIN = 0.25  # planes take part inside [-1.25, 1.25]^3 of the normalised space
FLAT, ON_SPHERE, ON_CONE = 0, 1, 2  # how a point sampled on a patch is put back on its surface


@dataclass
class Patches:
    verts: np.ndarray  # (N, 4, 3) flat polygon (a triangle repeats its last vertex)
    centre: np.ndarray  # (N, 3) where the patch's irradiance is computed (on the surface)
    normal: np.ndarray  # (N, 3) unit geometric normal at centre
    area: np.ndarray  # (N,)
    radius: np.ndarray  # (N,) largest distance from centre to a vertex
    mat: np.ndarray  # (N,) material index
    prim: np.ndarray  # (N,) primitive id (tracer/hits.py; -1 for planes)
    surf: np.ndarray  # (N,) FLAT, ON_SPHERE or ON_CONE
    surf_idx: np.ndarray  # (N,) the sphere's or cone's index
    flat: np.ndarray  # (N, 3) the flat polygon's centroid (where form factors are taken from)
    face: np.ndarray  # (N, 3) the flat polygon's unit normal, on `normal`'s side

    def __len__(self) -> int:
        return len(self.area)


def _quad_area(v: np.ndarray) -> np.ndarray:
    """Areas of flat polygons (k, 4, 3) (a repeated vertex adds nothing)."""
    s = np.cross(v[:, 0], v[:, 1]) + np.cross(v[:, 1], v[:, 2])
    s += np.cross(v[:, 2], v[:, 3]) + np.cross(v[:, 3], v[:, 0])
    return 0.5 * np.linalg.norm(s, axis=1)


def _centroid(v: np.ndarray) -> np.ndarray:
    """Area centroid of flat quads (k, 4, 3) as the two triangles (0, 1, 2) and (0, 2, 3)."""
    a1 = np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)
    a2 = np.linalg.norm(np.cross(v[:, 2] - v[:, 0], v[:, 3] - v[:, 0]), axis=1)
    c1 = (v[:, 0] + v[:, 1] + v[:, 2]) / 3.0
    c2 = (v[:, 0] + v[:, 2] + v[:, 3]) / 3.0
    tot = np.where(a1 + a2 > 0, a1 + a2, 1.0)
    return (a1[:, None] * c1 + a2[:, None] * c2) / tot[:, None]


def _frame(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors spanning the plane normal to unit n (3,)."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(n, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(n, e1)


def _icosahedron() -> np.ndarray:
    """The unit icosahedron's 20 faces (20, 3, 3), wound outward."""
    g = (1.0 + 5.0**0.5) / 2.0
    v = np.array(
        [
            [-1, g, 0],
            [1, g, 0],
            [-1, -g, 0],
            [1, -g, 0],
            [0, -1, g],
            [0, 1, g],
            [0, -1, -g],
            [0, 1, -g],
            [g, 0, -1],
            [g, 0, 1],
            [-g, 0, -1],
            [-g, 0, 1],
        ],
        float,
    )
    f = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
         [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
         [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]]  # fmt: skip
    return normalize(v)[np.array(f)]


def _spheres(prims: Primitives, s: float, out: list) -> None:
    """Geodesic spheres: the icosahedron's faces cut into f² triangles each, their vertices put
    on the sphere: a closed convex polyhedron of nearly equal flat triangles (no poles)."""
    ico = _icosahedron()
    for i in range(prims.n_spheres):
        c, r = prims.sph_center[i], float(prims.sph_radius[i])
        f = max(1, int(np.ceil(r * np.sqrt(4.0 * np.pi / 20.0) / s)))
        v = _subdivide(ico, f)
        out.append(("sphere", c + r * normalize(v.reshape(-1, 3)).reshape(v.shape), i))


def _cones(prims: Primitives, s: float, out: list) -> None:
    for i in range(prims.n_cones):
        b, a, h = prims.cone_base[i], prims.cone_axis[i], float(prims.cone_height[i])
        r0, slope = float(prims.cone_r0[i]), float(prims.cone_slope[i])
        r1 = r0 + slope * h
        slant = np.hypot(h, r1 - r0)
        n_t = max(1, int(np.ceil(slant / s)))
        n_phi = max(3, int(np.ceil(2.0 * np.pi * max(r0, r1) / s)))
        e1, e2 = _frame(a)
        t = np.linspace(0.0, h, n_t + 1)
        ph = np.linspace(0.0, 2.0 * np.pi, n_phi + 1)
        tt = np.stack([t[:-1], t[:-1], t[1:], t[1:]], axis=1)[:, None, :]  # (n_t, 1, 4)
        pp = np.stack([ph[:-1], ph[1:], ph[1:], ph[:-1]], axis=1)[None]  # (1, n_phi, 4)
        rad = r0 + slope * tt
        v = (b + tt[..., None] * a + rad[..., None] * (np.cos(pp)[..., None] * e1
             + np.sin(pp)[..., None] * e2))  # fmt: skip
        out.append(("cone", v.reshape(-1, 4, 3), i))


def _subdivide(tc: np.ndarray, m: int) -> np.ndarray:
    """Triangles tc (k, 3, 3) each cut into m² by a barycentric grid, as (k·m², 4, 3) (the
    last vertex repeated), triangle by triangle."""
    i, j = np.meshgrid(np.arange(m), np.arange(m), indexing="ij")
    up, dn = (i + j) <= m - 1, (i + j) <= m - 2
    iu, ju, id_, jd = i[up], j[up], i[dn], j[dn]
    bary = np.concatenate([
        np.stack([np.stack([iu, ju], 1), np.stack([iu + 1, ju], 1),
                  np.stack([iu, ju + 1], 1)], 1),
        np.stack([np.stack([id_ + 1, jd], 1), np.stack([id_ + 1, jd + 1], 1),
                  np.stack([id_, jd + 1], 1)], 1),
    ]) / m  # (m², 3 corners, 2)  # fmt: skip
    v0 = tc[:, 0][:, None, None]
    d1 = (tc[:, 1] - tc[:, 0])[:, None, None]
    d2 = (tc[:, 2] - tc[:, 0])[:, None, None]
    pts = v0 + bary[None, :, :, 0:1] * d1 + bary[None, :, :, 1:2] * d2  # (k, m², 3, 3)
    return np.concatenate([pts, pts[:, :, 2:3]], axis=2).reshape(-1, 4, 3)


def _triangles(prims: Primitives, s: float, out: list) -> None:
    tc = prims.tri_corners
    if not len(tc):
        return
    e = np.linalg.norm(tc - np.roll(tc, 1, axis=1), axis=2).max(axis=1)
    area = 0.5 * np.linalg.norm(np.cross(tc[:, 1] - tc[:, 0], tc[:, 2] - tc[:, 0]), axis=1)
    m = np.maximum(1, np.ceil(np.maximum(np.sqrt(area), e / 3.0) / s)).astype(np.int64)
    for mm in np.unique(m).tolist():
        ids = np.flatnonzero(m == mm)
        out.append(("tri", _subdivide(tc[ids], mm), np.repeat(ids, mm * mm)))


def _grid_squares(origin, e1, e2, uv: np.ndarray, s: float, inside) -> np.ndarray:
    """Squares of side s in the plane (origin, e1, e2) covering the polygon uv (m, 2), those
    whose centre `inside` accepts, as (k, 4, 3)."""
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    nu = max(1, int(np.ceil((hi[0] - lo[0]) / s)))
    nv = max(1, int(np.ceil((hi[1] - lo[1]) / s)))
    su, sv = (hi[0] - lo[0]) / nu, (hi[1] - lo[1]) / nv
    iu, iv = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    cu, cv = lo[0] + (iu.ravel() + 0.5) * su, lo[1] + (iv.ravel() + 0.5) * sv
    keep = inside(cu, cv)
    cu, cv = cu[keep], cv[keep]
    du = np.array([-0.5, 0.5, 0.5, -0.5]) * su
    dv = np.array([-0.5, -0.5, 0.5, 0.5]) * sv
    uu, vv = cu[:, None] + du, cv[:, None] + dv
    return origin + uu[..., None] * e1 + vv[..., None] * e2


def _crossing(poly: np.ndarray):
    """The even-odd inside test of a 2-D polygon (m, 2), vectorised over points."""

    def inside(x, y):
        a, b = poly, np.roll(poly, -1, axis=0)
        straddle = (a[:, 1][None] > y[:, None]) != (b[:, 1][None] > y[:, None])
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = a[:, 0] + (y[:, None] - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
        return ((straddle & (x[:, None] < xc)).sum(axis=1) & 1) == 1

    return inside


def _polygons(prims: Primitives, s: float, out: list) -> None:
    for i, verts in enumerate(prims.poly_vertices):
        n = prims.polys.normal[i]
        e1, e2 = _frame(n)
        o = verts[0]
        uv = np.stack([dot(verts - o, e1[None]), dot(verts - o, e2[None])], axis=1)
        q = _grid_squares(o, e1, e2, uv, s, _crossing(uv))
        if len(q):
            out.append(("poly", q, i))


def _cube_section(p: np.ndarray, n: np.ndarray, h: float) -> np.ndarray:
    """The convex polygon where the plane (p, n) cuts the cube [-h, h]^3, as points (k, 3)."""
    corners = np.array([[x, y, z] for x in (-h, h) for y in (-h, h) for z in (-h, h)])
    pts = []
    for a in range(8):
        for b in range(a + 1, 8):
            if np.count_nonzero(corners[a] != corners[b]) != 1:
                continue
            da, db = float(np.dot(corners[a] - p, n)), float(np.dot(corners[b] - p, n))
            if (da <= 0 < db) or (db <= 0 < da):
                t = da / (da - db)
                pts.append(corners[a] + t * (corners[b] - corners[a]))
    return np.array(pts).reshape(-1, 3)


def _planes(prims: Primitives, s: float, out: list) -> None:
    for i in range(len(prims.plane_point)):
        p, n = prims.plane_point[i], prims.plane_normal[i]
        sec = _cube_section(p, n, 1.0 + PLANE_MARGIN)
        if len(sec) < 3:
            continue
        e1, e2 = _frame(n)
        o = p
        uv = np.stack([dot(sec - o, e1[None]), dot(sec - o, e2[None])], axis=1)
        ctr = uv.mean(axis=0)
        uv = uv[np.argsort(np.arctan2(uv[:, 1] - ctr[1], uv[:, 0] - ctr[0]))]  # convex: by angle
        q = _grid_squares(o, e1, e2, uv, s, _crossing(uv))
        if len(q):
            out.append(("plane", q, i))


def build_patches(prims: Primitives, s: float) -> Patches:
    """Every surface of `prims` cut into patches of about s (normalised units)."""
    parts: list = []
    _spheres(prims, s, parts)
    _cones(prims, s, parts)
    _polygons(prims, s, parts)
    _triangles(prims, s, parts)
    _planes(prims, s, parts)
    n_s, n_c, n_a = prims.n_spheres, prims.n_cones, prims.n_analytic
    cols: dict[str, list] = {k: [] for k in ("v", "c", "n", "mat", "prim", "surf", "idx")}
    for kind, v, i in parts:
        k = len(v)
        c = _centroid(v)
        if kind == "sphere":
            ctr, r = prims.sph_center[i], prims.sph_radius[i]
            nrm = normalize(c - ctr)
            c = ctr + r * nrm
            mat, prim, surf = prims.sph_mat[i], i, ON_SPHERE
        elif kind == "cone":
            c = on_cone(prims, np.full(k, i), c)
            nrm = cone_normal(prims, np.full(k, i), c)
            mat, prim, surf = prims.cone_mat[i], n_s + i, ON_CONE
        elif kind == "poly":
            nrm = np.broadcast_to(prims.polys.normal[i], (k, 3))
            mat, prim, surf = prims.poly_mat[i], n_s + n_c + i, FLAT
        elif kind == "plane":
            nrm = np.broadcast_to(prims.plane_normal[i], (k, 3))
            mat, prim, surf = prims.plane_mat[i], -1, FLAT
        else:  # triangles: i is each sub-triangle's triangle
            nrm, mat, prim, surf = prims.tri_ng[i], prims.tri_mat[i], n_a + i, FLAT
        cols["v"].append(v)
        cols["c"].append(c)
        cols["n"].append(np.asarray(nrm, float).reshape(k, 3))
        cols["mat"].append(np.broadcast_to(mat, (k,)))
        cols["prim"].append(np.broadcast_to(prim, (k,)))
        cols["surf"].append(np.full(k, surf))
        cols["idx"].append(np.broadcast_to(i if kind in ("sphere", "cone") else 0, (k,)))
    if not parts:
        z = np.zeros((0, 3))
        return Patches(np.zeros((0, 4, 3)), z, z, np.zeros(0), np.zeros(0),
                       *(np.zeros(0, np.int64) for _ in range(4)), z, z)  # fmt: skip
    v = np.concatenate(cols["v"])
    c = np.concatenate(cols["c"])
    area = _quad_area(v)
    keep = area > 0.0
    c, v = c[keep], v[keep]
    radius = np.linalg.norm(v - c[:, None], axis=2).max(axis=1)

    def cat(key, dtype):
        return np.concatenate(cols[key]).astype(dtype)[keep]

    nrm = cat("n", np.float64)
    face = np.cross(v[:, 0], v[:, 1]) + np.cross(v[:, 1], v[:, 2])
    face = normalize(face + np.cross(v[:, 2], v[:, 3]) + np.cross(v[:, 3], v[:, 0]))
    face *= np.where(dot(face, nrm) < 0.0, -1.0, 1.0)[:, None]
    return Patches(
        v,
        c,
        nrm,
        area[keep],
        radius,
        cat("mat", np.int64),
        cat("prim", np.int64),
        cat("surf", np.int64),
        cat("idx", np.int64),
        _centroid(v),
        face,
    )


def on_cone(prims: Primitives, i: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Points x (k, 3) moved radially onto cones i (k,)."""
    b, a = prims.cone_base[i], prims.cone_axis[i]
    t = dot(x - b, a)
    radial = x - b - t[:, None] * a
    rl = np.linalg.norm(radial, axis=1)
    rad = prims.cone_r0[i] + prims.cone_slope[i] * t
    return b + t[:, None] * a + radial * (rad / np.where(rl > 0, rl, 1.0))[:, None]


def cone_normal(prims: Primitives, i: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Outward unit normals of cones i at their points x (tracer/geometry/cone.py's)."""
    b, a, slope = prims.cone_base[i], prims.cone_axis[i], prims.cone_slope[i]
    t = dot(x - b, a)
    radial = normalize(x - b - t[:, None] * a)
    return normalize(radial - slope[:, None] * a)


def on_surface(prims: Primitives, p: Patches, rows: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Points x (k, 3) sampled on the flat patches `rows`, put back on their true surfaces."""
    surf = p.surf[rows]
    out = x.copy()
    sph = np.flatnonzero(surf == ON_SPHERE)
    if len(sph):
        i = p.surf_idx[rows[sph]]
        ctr = prims.sph_center[i]
        out[sph] = ctr + prims.sph_radius[i][:, None] * normalize(x[sph] - ctr)
    con = np.flatnonzero(surf == ON_CONE)
    if len(con):
        out[con] = on_cone(prims, p.surf_idx[rows[con]], x[con])
    return out
