"""A scene compiled for tracing: arrays in a normalised space, materials, lights, Embree scenes.

Normalised space: x' = (x − centre) / scale, with the centre and half-size of the bounding box of
the finite geometry. Everything Embree (float32) sees is then O(1) whatever the scene's scale or
translation, so one set of relative epsilons serves scenes from 1e-4 to 1e6 wide and placed 1e5
from the origin. Shading is invariant under this map except the checker, which is evaluated at the
world-space point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import native
from .accel import RESTART, EmbreeMesh, ball_triangle_pairs, csr, neighbour_table, overlap_pairs
from .camera import Camera
from .geometry import cone as cone_geo
from .geometry import proxies
from .geometry import sphere as sphere_geo
from .geometry.polygon import Polygons, convex_mask, newell_normals
from .intersect import CONE, PLANE, POLYGON, SPHERE, TRIANGLE, Geometry, Hits
from .loaders.meshes import object_arrays
from .native.hits import NativeGeometry
from .vec import dot, normalize, take

# a surface this close to a non-convex polygon's plane (normalised units, relative to
# max(1, |offset|)) is its coplanar partner: 64x the hull walk's restart step (accel.RESTART)
# with margin, so nothing the step can jump over is left out
COPLANAR_TOL = 1e-4

SPAWN_EPS = 2e-5  # secondary/shadow origin offset along Ng, relative to max(1, |P'|) (normalised)


@dataclass
class Materials:
    """Material table, one row per material (index = position in the scene's dict)."""

    names: list[str]
    color: np.ndarray  # (M, 3)
    ka: np.ndarray  # (M,)
    kd: np.ndarray
    ks: np.ndarray
    shininess: np.ndarray
    kr: np.ndarray
    kt: np.ndarray
    ior: np.ndarray
    checker: np.ndarray  # (M,) bool
    checker_color: np.ndarray  # (M, 3)
    checker_size: np.ndarray  # (M,)

    @classmethod
    def build(cls, materials: dict) -> Materials:
        names = list(materials)
        ms = [materials[k] for k in names]

        def col(attr):
            return np.array([getattr(m, attr) for m in ms], dtype=np.float64)

        chk = [m.checker for m in ms]
        return cls(
            names,
            col("color").reshape(-1, 3),
            col("ka"),
            col("kd"),
            col("ks"),
            col("shininess"),
            col("kr"),
            col("kt"),
            col("ior"),
            np.array([c is not None for c in chk], dtype=bool),
            np.array([c.color if c else (0.0, 0.0, 0.0) for c in chk], dtype=np.float64).reshape(
                -1, 3
            ),
            np.array([c.size if c else 1.0 for c in chk], dtype=np.float64),
        )


@dataclass
class Surface:
    """What shading needs at each hit: point, unit geometric and shading normals, material."""

    p: np.ndarray  # (k, 3) normalised space
    ng: np.ndarray  # (k, 3) outward geometric normal (as the primitive defines it)
    ns: np.ndarray  # (k, 3) shading normal (interpolated for smooth triangles)
    mat: np.ndarray  # (k,) material index
    prim: np.ndarray  # (k,) analytic id (−1 for planes and triangles)


class World:
    """The prepared scene. Build once per process; render any number of tiles from it."""

    def __init__(self, scene):
        self.scene = scene
        img = scene.image
        self.width, self.height = img.width, img.height
        self.spp, self.max_depth, self.seed = img.spp, img.max_depth, img.seed
        self.background = np.array(scene.background, dtype=np.float64)
        self.ambient = np.array(scene.ambient, dtype=np.float64)
        self.materials = Materials.build(scene.materials)
        mat_index = {name: i for i, name in enumerate(self.materials.names)}
        self._collect(scene, mat_index)
        cam = scene.camera
        self.camera = Camera.build(
            self.to_local(np.array(cam.eye, dtype=np.float64)),
            self.to_local(np.array(cam.look_at, dtype=np.float64)),
            cam.up,
            cam.fov_y_deg,
            self.width,
            self.height,
        )
        self.light_pos = self.to_local(
            np.array([lt.position for lt in scene.lights], dtype=np.float64).reshape(-1, 3)
        )
        self.light_color = np.array([lt.color for lt in scene.lights], dtype=np.float64).reshape(
            -1, 3
        )
        self.geometry = self._build_geometry()

    # -- normalised space ---------------------------------------------------------------------
    def to_local(self, x: np.ndarray) -> np.ndarray:
        return (x - self.centre) / self.scale

    def to_world(self, x: np.ndarray) -> np.ndarray:
        return x * self.scale + self.centre

    def _collect(self, scene, mat_index) -> None:
        """Read every object into world-space arrays and lists; fix the normalisation from their
        bounds. Spheres and cones become arrays in one pass (SPD's scenes hold 8,000 of them)."""
        planes, polys, tris = [], [], []
        sph: list[tuple] = []
        cones: list[tuple] = []
        lo, hi = [], []
        for index, obj in enumerate(scene.objects):
            m = mat_index[obj.material]
            kind = obj.type
            if kind == "sphere":
                sph.append((*obj.center, obj.radius, m))
            elif kind == "cone":
                cones.append((*obj.base, *obj.apex, obj.base_radius, obj.apex_radius, m))
            elif kind == "polygon":
                polys.append((np.array(obj.vertices, float), m))
            elif kind == "plane":
                planes.append((np.array(obj.point, float), np.array(obj.normal, float), m))
            else:
                v, f, vn = object_arrays(scene, index)
                tris.append((np.asarray(v, float), np.asarray(f, np.int64), vn, m))
                if len(v):
                    lo.append(v.min(0))
                    hi.append(v.max(0))
        sph_a = np.array(sph, float).reshape(-1, 5)
        spheres = (sph_a[:, :3], sph_a[:, 3], sph_a[:, 4].astype(np.int64))
        cone_a = np.array(cones, float).reshape(-1, 9)
        cones = (cone_a[:, 0:3], cone_a[:, 6], cone_a[:, 3:6], cone_a[:, 7],
                 cone_a[:, 8].astype(np.int64))  # fmt: skip
        if len(sph_a):
            lo.append((spheres[0] - spheres[1][:, None]).min(0))
            hi.append((spheres[0] + spheres[1][:, None]).max(0))
        if len(cone_a):
            rr = np.maximum(cones[1], cones[3])[:, None]
            lo.append((np.minimum(cones[0], cones[2]) - rr).min(0))
            hi.append((np.maximum(cones[0], cones[2]) + rr).max(0))
        if polys:
            allv = np.concatenate([v for v, _ in polys])
            lo.append(allv.min(0))
            hi.append(allv.max(0))
        if lo:
            blo, bhi = np.min(lo, axis=0), np.max(hi, axis=0)
            self.centre = (blo + bhi) / 2.0
            self.scale = float(max((bhi - blo).max() / 2.0, 1e-300))
        else:  # planes only: the camera's distance sets the scale
            cam = scene.camera
            self.centre = np.array(cam.look_at, dtype=np.float64)
            self.scale = float(np.linalg.norm(np.subtract(cam.eye, cam.look_at)))
        self._raw = (planes, spheres, cones, polys, tris)

    def _build_geometry(self) -> Geometry:
        planes, spheres, cones, polys, tris = self._raw
        del self._raw
        loc = self.to_local
        # planes
        pp = np.array([loc(p) for p, _, _ in planes]).reshape(-1, 3)
        pn = normalize(np.array([n for _, n, _ in planes], float).reshape(-1, 3))
        self.plane_mat = np.array([m for *_, m in planes], np.int64)
        # spheres and cones
        sc, sr = loc(spheres[0]), spheres[1] / self.scale
        self.sphere_mat = spheres[2]
        cb, ca = loc(cones[0]), loc(cones[2])
        axis = ca - cb
        ch = np.linalg.norm(axis, axis=1)
        axis = axis / np.where(ch > 0, ch, 1.0)[:, None]
        r0, r1 = cones[1] / self.scale, cones[3] / self.scale
        slope = (r1 - r0) / np.where(ch > 0, ch, 1.0)
        self.cone_mat = cones[4]
        # polygons: convex ones become exact triangle fans, the rest keep the crossing test;
        # processed in batches of equal vertex count (gears has 9,345 polygons)
        concave, concave_mat = [], []
        by_size: dict[int, list[int]] = {}
        for i, (v, _) in enumerate(polys):
            by_size.setdefault(len(v), []).append(i)
        # a repeated vertex (zero-length edge) would hide the turn it sits on from the convexity
        # test; the polygon is the same without it (checked batch by batch; the rare polygon
        # with one is moved to the batch of its new size)
        for m_count in sorted(by_size, reverse=True):
            ids = by_size[m_count]
            batch = np.stack([polys[i][0] for i in ids])
            distinct = (batch != np.roll(batch, 1, axis=1)).any(axis=2)
            for j in np.flatnonzero(~distinct.all(axis=1)):
                v, m = polys[ids[j]]
                polys[ids[j]] = (v := v[distinct[j]], m)
                by_size.setdefault(len(v), []).append(ids[j])
            by_size[m_count] = [i for i in ids if len(polys[i][0]) == m_count]
        for m_count, ids in by_size.items():
            if m_count < 3 or not ids:
                continue
            batch = loc(np.stack([polys[i][0] for i in ids]))
            mats = np.array([polys[i][1] for i in ids], np.int64)
            convex = convex_mask(batch, newell_normals(batch))
            fan = np.stack([np.zeros(m_count - 2, int), np.arange(1, m_count - 1),
                            np.arange(2, m_count)], 1)  # fmt: skip
            if convex.any():
                cb_ = batch[convex]
                k = len(cb_)
                faces = (fan[None] + (np.arange(k) * m_count)[:, None, None]).reshape(-1, 3)
                tris.append((cb_.reshape(-1, 3), faces, None, np.repeat(mats[convex],
                             m_count - 2), True))  # fmt: skip
            for j in np.flatnonzero(~convex):
                concave.append(batch[j])
                concave_mat.append(int(mats[j]))
        self.poly_mat = np.array(concave_mat, np.int64)
        polyset = Polygons.build(concave)
        # exact triangles
        tv, tn, tmat, vsets = [], [], [], []
        for entry in tris:
            v, f, vn, m = entry[:4]
            v = v if len(entry) == 5 else loc(v)  # fans are already local
            corners = v[f]
            ng = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
            area = np.linalg.norm(ng, axis=1)
            good = area > 0.0  # zero-area triangles cannot be hit
            corners, ng, f = corners[good], ng[good] / area[good][:, None], f[good]
            tv.append(corners)
            tn.append(ng)
            tmat.append(np.full(len(f), m, np.int64) if np.isscalar(m) else np.asarray(m)[good])
            vsets.append(normalize(np.asarray(vn, float)[f.ravel()]).reshape(-1, 3, 3)
                         if vn is not None else np.repeat(ng[:, None, :], 3, axis=1))  # fmt: skip
        if tv:
            corners = np.concatenate(tv)
            self.tri_ng = np.concatenate(tn)
            self.tri_vn = np.concatenate(vsets)
            self.tri_mat = np.concatenate(tmat)
        else:
            corners = np.zeros((0, 3, 3))
            self.tri_ng = np.zeros((0, 3))
            self.tri_vn = np.zeros((0, 3, 3))
            self.tri_mat = np.zeros(0, np.int64)
        geo = Geometry(
            pp, pn, corners[:, 0].copy(), self.tri_ng, sc, sr, cb, axis, ch, r0, slope, polyset
        )
        lib = native.load()
        if lib is not None:  # the compiled hits stage: no hulls to build
            return NativeGeometry.build(geo, lib, corners, concave)
        hull_v, hull_f = self._build_hulls(geo, concave, r1, corners)
        verts = np.concatenate([corners.reshape(-1, 3), hull_v])
        faces = np.concatenate(
            [np.arange(3 * len(corners)).reshape(-1, 3), hull_f + 3 * len(corners)]
        )
        if len(faces):
            geo.embree = EmbreeMesh(verts, faces)
        return geo

    def _build_hulls(self, geo: Geometry, concave: list, r1: np.ndarray, corners: np.ndarray):
        """Fill geo's hull tables; return the hull mesh (vertices, faces)."""
        parts_v, parts_f, parts_o, lo, hi = [], [], [], [], []
        base_id, vbase = 0, 0
        volumetric = []
        groups = []
        if geo.n_spheres:
            groups.append(proxies.sphere_hulls(geo.sph_center, geo.sph_radius) + (True,))
        if geo.n_cones:
            groups.append(
                proxies.cone_hulls(geo.cone_base, geo.cone_axis, geo.cone_height, geo.cone_r0, r1)
                + (True,)
            )
        if concave:
            groups.append(proxies.polygon_hulls(concave, geo.polys.normal) + (False,))
        if not groups:
            return np.zeros((0, 3)), np.zeros((0, 3), np.int64)
        balls_c, balls_r = [], []
        for v, f, owner, vol in groups:
            k = int(owner.max()) + 1
            parts_v.append(v)
            parts_f.append(f + vbase)
            parts_o.append(owner + base_id)
            per = v.reshape(k, -1, 3)  # every group lays out its vertices primitive by primitive
            lo_k, hi_k = per.min(axis=1), per.max(axis=1)
            centre = (lo_k + hi_k) / 2.0
            lo.append(lo_k)
            hi.append(hi_k)
            balls_c.append(centre)
            balls_r.append(np.sqrt(((per - centre[:, None, :]) ** 2).sum(axis=2).max(axis=1)))
            volumetric.append(np.full(k, vol))
            base_id += k
            vbase += len(v)
        lo, hi = np.concatenate(lo), np.concatenate(hi)
        volumetric = np.concatenate(volumetric)
        hv = np.concatenate(parts_v)
        owner = np.concatenate(parts_o)
        hf = np.concatenate(parts_f)
        ball_c, ball_r = np.concatenate(balls_c), np.concatenate(balls_r)
        shell = np.zeros(len(lo))
        shell[: geo.n_spheres] = geo.sph_radius
        geo.nbr_start, geo.nbr = neighbour_table(lo, hi, volumetric, ball_c, ball_r, shell)
        geo.ball_c, geo.ball_r = ball_c, ball_r
        # isolated: no other hull and no triangle meets the hull's bounding ball
        blo, bhi = ball_c - ball_r[:, None], ball_c + ball_r[:, None]
        i, j = overlap_pairs(blo, bhi)
        meet = np.linalg.norm(ball_c[i] - ball_c[j], axis=1) <= (ball_r[i] + ball_r[j]) * (1 + 1e-9)
        alone = np.ones(len(lo), bool)
        alone[i[meet]] = False
        vol = np.flatnonzero(volumetric)  # flat hulls need no (ball, triangle) pairs
        tb, tt = ball_triangle_pairs(ball_c[vol], ball_r[vol], corners.min(axis=1),
                                     corners.max(axis=1))  # fmt: skip
        tb = vol[tb]
        touched = np.zeros(len(lo), bool)
        touched[tb] = True
        geo.isolated = alone & volumetric & ~touched
        if concave:
            self._coplanar_partners(geo, groups[-1][0], corners, i[meet], j[meet])
        # rays leaving a triangle may start inside a hull too: the hulls whose ball meets that
        # triangle's box are its up-front tests (ids after the analytic ones: A + f). Planes
        # get none (their lists would hold every hull resting on them); a shadow segment that
        # ends inside a hull crosses none of its faces, so each light lists the hulls holding it
        n_a, n_t = len(lo), len(corners)
        vt = volumetric[tb]
        rows = np.concatenate([np.repeat(np.arange(n_a), np.diff(geo.nbr_start)), n_a + tt[vt]])
        cols = np.concatenate([geo.nbr, tb[vt]])
        geo.nbr_start, geo.nbr = csr(rows.astype(np.int64), cols.astype(np.int64), n_a + n_t)
        lp = self.light_pos[:, None, :] - ball_c[None, :, :]
        inside = ((lp**2).sum(axis=2) <= (ball_r**2)[None, :]) & volumetric[None, :]
        geo.light_hulls = [np.flatnonzero(row) for row in inside]
        eye = self.camera.eye
        geo.eye_prims = np.flatnonzero(volumetric & (lo <= eye).all(1) & (hi >= eye).all(1))
        geo.hull_owner = owner
        return hv, hf

    def _coplanar_partners(self, geo: Geometry, rect_v, corners, i, j) -> None:
        """Fill geo.flat_*: for each non-convex polygon, the exact triangles and the other
        non-convex polygons that lie in its plane (every vertex within COPLANAR_TOL) and meet
        its rectangle's bounding ball (see Geometry._partners)."""
        a0 = geo.n_spheres + geo.n_cones
        k = len(geo.polys.edge_count)
        n, off = geo.polys.normal, dot(geo.polys.normal, geo.polys.point)
        tol = COPLANAR_TOL * np.maximum(1.0, np.abs(off))
        # triangles in a polygon's plane (every corner within tol of it) whose box meets the
        # polygon's ball
        if k * len(corners) <= 50_000_000:  # few polygons: first corners, all pairs
            pb, tt = np.nonzero(np.abs(n @ corners[:, 0].T - off[:, None]) <= tol[:, None])
        else:  # many: the (ball, triangle box) sweep first
            pb, tt = ball_triangle_pairs(geo.ball_c[a0:], geo.ball_r[a0:], corners.min(axis=1),
                                         corners.max(axis=1))  # fmt: skip
        gap = np.abs(np.einsum("pj,pmj->pm", n[pb], corners[tt]) - off[pb, None]).max(axis=1)
        pb, tt = pb[gap <= tol[pb]], tt[gap <= tol[pb]]
        c, r = geo.ball_c[a0 + pb], geo.ball_r[a0 + pb]
        box = corners[tt]
        gap = np.maximum(np.maximum(box.min(axis=1) - c, c - box.max(axis=1)), 0.0)
        near = (gap * gap).sum(axis=1) <= (r * (1 + 1e-9)) ** 2
        pb, tt = pb[near], tt[near]
        sel = (i >= a0) & (j >= a0)
        pi, pj = i[sel] - a0, j[sel] - a0
        rect = rect_v.reshape(k, 4, 3)
        gap = np.abs(np.einsum("pj,pmj->pm", n[pi], rect[pj]) - off[pi, None]).max(axis=1)
        pi, pj = pi[gap <= tol[pi]], pj[gap <= tol[pi]]
        faces, slot = np.unique(tt, return_inverse=True)
        geo.flat_face = faces.astype(np.int64)
        geo.flat_corners = corners[faces]
        rows = np.concatenate([pb, pi]).astype(np.int64)
        cols = np.concatenate([geo.n_analytic + slot, a0 + pj]).astype(np.int64)
        # each entry's box: the triangle's or the polygon rectangle's, padded by the tolerance
        # and the restart step, so a crossing point it may hold is never cut
        lo = np.concatenate([corners[tt].min(axis=1), rect[pj].min(axis=1)])
        hi = np.concatenate([corners[tt].max(axis=1), rect[pj].max(axis=1)])
        pad = (tol[rows] + 64 * RESTART * np.maximum(1.0, np.abs(lo).max(axis=1)))[:, None]
        order = np.lexsort((cols, rows))  # csr's order
        geo.flat_start, geo.flat_nbr = csr(rows, cols, k)
        geo.flat_lo, geo.flat_hi = (lo - pad)[order], (hi + pad)[order]

    # -- surfaces -----------------------------------------------------------------------------
    def surface(self, h: Hits, rows: np.ndarray, o: np.ndarray, d: np.ndarray) -> Surface:
        """Surface data for the hit rays `rows` (rays o, d given for those rows).

        Kind by kind, only the kinds present, by index arrays (np.take, not fancy or boolean
        indexing on (n, 3) arrays); a batch of one kind is taken whole."""
        geo = self.geometry
        t, kind, idx = h.t.take(rows), h.kind.take(rows), h.idx.take(rows)
        p = o + t[:, None] * d
        k = len(rows)
        ng = np.empty((k, 3))
        mat = np.empty(k, np.int64)
        prim = np.full(k, -1, np.int64)
        smooth = None
        n_a, n_s, n_c = geo.n_analytic, geo.n_spheres, geo.n_cones
        counts = np.bincount(kind, minlength=POLYGON + 1)
        for kd in np.flatnonzero(counts[1:]) + 1:  # kind 0 (a miss) is never among rows
            whole = counts[kd] == k
            sel = slice(None) if whole else np.flatnonzero(kind == kd)
            i = idx if whole else idx.take(sel)
            if kd == PLANE:
                ng[sel], mat[sel] = take(geo.plane_normal, i), self.plane_mat.take(i)
            elif kd == TRIANGLE:
                ng[sel], mat[sel] = take(self.tri_ng, i), self.tri_mat.take(i)
                if n_a:
                    prim[sel] = n_a + i
                r = rows if whole else rows.take(sel)
                u, v = h.u.take(r)[:, None], h.v.take(r)[:, None]
                vn = take(self.tri_vn, i)
                smooth = (sel, normalize((1.0 - u - v) * vn[:, 0] + u * vn[:, 1] + v * vn[:, 2]))
            elif kd == SPHERE:
                pk = p if whole else take(p, sel)
                ng[sel] = sphere_geo.normal(take(geo.sph_center, i), geo.sph_radius.take(i), pk)
                mat[sel], prim[sel] = self.sphere_mat.take(i), i
            elif kd == CONE:
                pk = p if whole else take(p, sel)
                ng[sel] = cone_geo.normal(take(geo.cone_base, i), take(geo.cone_axis, i),
                                          geo.cone_slope.take(i), geo.cone_r0.take(i),
                                          pk)  # fmt: skip
                mat[sel], prim[sel] = self.cone_mat.take(i), i + n_s
            else:
                ng[sel], mat[sel] = take(geo.polys.normal, i), self.poly_mat.take(i)
                prim[sel] = i + n_s + n_c
        ns = ng.copy()  # the shading normal: ng, but interpolated on (smooth) triangles
        if smooth is not None:
            ns[smooth[0]] = smooth[1]
        return Surface(p, ng, ns, mat, prim)
