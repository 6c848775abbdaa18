"""A scene compiled for tracing: arrays in a normalised space, materials, lights, the hits stage.

Normalised space: x' = (x − centre) / scale, with the centre and half-size of the bounding box of
the finite geometry. Everything Embree (float32) sees is then O(1) whatever the scene's scale or
translation. Shading is invariant under this map except the checker, which is evaluated at the
world-space point.

Precision does not come from this one space: spheres, cones, planes and polygons are tested in
float64 from the float64 ray, and rays leave each hit by an offset from that hit's own error
(tracer/spawn.py). Triangles are Embree's float32 ones where every object of the scene is at
least F32_FEATURE of its normalised magnitude across (then float32's rounding, and the offset
SPAWN_EPS that clears it, are far below every object); in a scene with a smaller object (a
0.3-wide scene on a planet of radius 1e7, a 1e-4 object beside a 1e3 one) every triangle is
float64 user geometry instead (`Primitives.tri_float64`), exact and offset like the rest.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera import Camera
from .caustics import build as build_photon_map
from .geometry.polygon import Polygons, convex_mask, newell_normals
from .hits import Primitives
from .loaders.meshes import object_arrays
from .native.hits import NativeHits
from .object_table import CONE, POLYGON, SPHERE
from .photon_map import Lookup, PhotonMap
from .radiosity import RadiositySolution, solve
from .radiosity_gather import Gather
from .scene import Scene
from .vec import max_abs, normalize

# Embree's float32 triangles serve a scene whose every object is at least this wide, relative to
# max(1, its normalised magnitude): float32 rounds at 6e-8 of that, the float32 spawn offset is
# 2e-5 of it (tracer/spawn.py), 0.2 % of such an object. The SPD scenes' smallest objects are
# 0.012 (balls_s4's spheres) and up.
F32_FEATURE = 1e-2


def _feature(lo: np.ndarray, hi: np.ndarray) -> float:
    """The smallest (extent / max(1, magnitude)) of objects with normalised bounds lo, hi (k, 3)."""
    if len(lo) == 0:
        return np.inf
    extent = (hi - lo).max(axis=1)
    return float((extent / np.maximum(1.0, np.maximum(max_abs(lo), max_abs(hi)))).min())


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
    emission: np.ndarray  # (M, 3) (scene-v1 extension; zeros where none)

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
            col("emission").reshape(-1, 3),
        )


class World:
    """The prepared scene. Build once per process; render any number of tiles from it."""

    def __init__(self, scene: Scene, radiosity: RadiositySolution | None = None,
                 caustics: PhotonMap | None = None):  # fmt: skip
        """`radiosity`: the scene's radiosity solution (tracer/radiosity.py's solve), computed
        here when the scene has ``radiosity`` and none is given (ignored when it has not).
        `caustics`: the scene's photon map (tracer/caustics.py's build), likewise."""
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
        self.prims: Primitives = self._build_primitives()
        self.hits = NativeHits(self.prims)  # tracer/hits.py's HitsStage, and the fused shade
        # the extensions beyond Whitted (tracer/radiosity_gather.py); all off for a v1 scene
        self.emissive = bool((self.materials.emission > 0.0).any())
        self.radiosity: RadiositySolution | None = None
        self.gather: Gather | None = None
        self.radiosity_counters: dict | None = None  # the solve's rays, kept out of the tiles'
        if scene.radiosity is not None:
            self.ambient = np.zeros(3)  # radiosity replaces the ambient term
            if radiosity is None:
                radiosity = solve(self)
                self.radiosity_counters = self.hits.counters.as_dict()
                self.hits.counters.__init__()  # tiles count their own rays from zero
            self.attach_radiosity(radiosity)
        self.photon_map: PhotonMap | None = None
        self.caustics_lookup: Lookup | None = None  # None also when the map has no photons
        self.caustics_counters: dict | None = None  # the photon rays, kept out of the tiles'
        if scene.caustics is not None:
            if caustics is None:
                saved = self.hits.counters.as_dict()
                caustics = build_photon_map(self)
                self.caustics_counters = {k: v - saved[k] for k, v in
                                          self.hits.counters.as_dict().items()}  # fmt: skip
                for k, v in saved.items():
                    setattr(self.hits.counters, k, v)
            self.attach_caustics(caustics)
        self.extended = self.emissive or self.gather is not None or (
            self.caustics_lookup is not None)  # fmt: skip

    def attach_radiosity(self, solution: RadiositySolution) -> None:
        """Use `solution` (this scene's, e.g. computed once by the farm and shipped as bytes)."""
        if self.scene.radiosity is None:
            raise ValueError("the scene has no radiosity block")
        self.radiosity = solution
        self.gather = Gather(solution)

    def attach_caustics(self, photon_map: PhotonMap) -> None:
        """Use `photon_map` (this scene's, e.g. built once by the farm and shipped as bytes). An
        empty map adds nothing: the scene then renders exactly as without ``caustics``."""
        if self.scene.caustics is None:
            raise ValueError("the scene has no caustics block")
        self.photon_map = photon_map
        self.caustics_lookup = Lookup(photon_map) if len(photon_map) else None
        if hasattr(self, "extended"):
            self.extended = self.emissive or self.gather is not None or (
                self.caustics_lookup is not None)  # fmt: skip

    # -- normalised space ---------------------------------------------------------------------
    def to_local(self, x: np.ndarray) -> np.ndarray:
        return (x - self.centre) / self.scale

    def to_world(self, x: np.ndarray) -> np.ndarray:
        return x * self.scale + self.centre

    def _collect(self, scene, mat_index) -> None:
        """Read every object into world-space arrays; fix the normalisation from their bounds.
        Spheres, cones and polygons come as the scene's arrays (tracer/object_table.py); the
        other kinds (planes, triangles, meshes: few) one by one."""
        table = scene.objects
        planes, tris = [], []
        lo, hi = [], []
        for index, obj in table.models.items():  # document order
            m = mat_index[obj.material]
            if obj.type == "plane":
                planes.append((np.array(obj.point, float), np.array(obj.normal, float), m))
            else:
                v, f, vn = object_arrays(scene, index)
                tris.append((np.asarray(v, float), np.asarray(f, np.int64), vn, m))
                if len(v):
                    lo.append(v.min(0))
                    hi.append(v.max(0))
        to_world = np.array([mat_index[n] for n in table.names] + [0], np.int64)

        def mats(kind: int) -> np.ndarray:
            return to_world[table.material[table.array_kind == kind]]

        spheres = (table.sph_center, table.sph_radius, mats(SPHERE))
        cones = (table.cone_base, table.cone_base_radius, table.cone_apex,
                 table.cone_apex_radius, mats(CONE))  # fmt: skip
        polys = (table.poly_start, table.poly_vertices, mats(POLYGON))
        if len(spheres[1]):
            lo.append((spheres[0] - spheres[1][:, None]).min(0))
            hi.append((spheres[0] + spheres[1][:, None]).max(0))
        if len(cones[1]):
            rr = np.maximum(cones[1], cones[3])[:, None]
            lo.append((np.minimum(cones[0], cones[2]) - rr).min(0))
            hi.append((np.maximum(cones[0], cones[2]) + rr).max(0))
        if len(polys[1]):
            lo.append(polys[1].min(0))
            hi.append(polys[1].max(0))
        if lo:
            blo, bhi = np.min(lo, axis=0), np.max(hi, axis=0)
            self.centre = (blo + bhi) / 2.0
            self.scale = float(max((bhi - blo).max() / 2.0, 1e-300))
        else:  # planes only: the camera's distance sets the scale
            cam = scene.camera
            self.centre = np.array(cam.look_at, dtype=np.float64)
            self.scale = float(np.linalg.norm(np.subtract(cam.eye, cam.look_at)))
        self._raw = (planes, spheres, cones, polys, tris)

    def _build_primitives(self) -> Primitives:
        planes, spheres, cones, polys, tris = self._raw
        del self._raw
        loc = self.to_local
        # planes
        pp = np.array([loc(p) for p, _, _ in planes]).reshape(-1, 3)
        pn = normalize(np.array([n for _, n, _ in planes], float).reshape(-1, 3))
        plane_mat = np.array([m for *_, m in planes], np.int64)
        # spheres and cones
        sc, sr = loc(spheres[0]), spheres[1] / self.scale
        cb, ca = loc(cones[0]), loc(cones[2])
        rr = np.maximum(cones[1], cones[3])[:, None] / self.scale
        feature = min(_feature(sc - sr[:, None], sc + sr[:, None]),
                      _feature(np.minimum(cb, ca) - rr, np.maximum(cb, ca) + rr))  # fmt: skip
        axis = ca - cb
        ch = np.linalg.norm(axis, axis=1)
        axis = axis / np.where(ch > 0, ch, 1.0)[:, None]
        r0, r1 = cones[1] / self.scale, cones[3] / self.scale
        slope = (r1 - r0) / np.where(ch > 0, ch, 1.0)
        # polygons: convex ones become exact triangle fans, the rest keep the crossing test;
        # processed in batches of equal vertex count (gears has 9,345 polygons)
        concave, concave_mat = [], []
        start, flat, pmat = polys
        counts = np.diff(start)
        sizes, first = np.unique(counts, return_index=True)
        by_size = {int(m): np.flatnonzero(counts == m) for m in sizes[np.argsort(first)]}
        moved: dict[int, np.ndarray] = {}  # polygon -> its vertices without repeats

        def gather(ids: np.ndarray, m_count: int) -> np.ndarray:
            batch = flat[start[ids][:, None] + np.arange(m_count)] if len(ids) else np.zeros(
                (0, m_count, 3))  # fmt: skip
            if moved:
                for j, i in enumerate(ids.tolist()):
                    if i in moved:
                        batch[j] = moved[i]
            return batch

        # a repeated vertex (zero-length edge) would hide the turn it sits on from the convexity
        # test; the polygon is the same without it (checked batch by batch; the rare polygon
        # with one is moved to the batch of its new size)
        for m_count in sorted(by_size, reverse=True):
            ids = by_size[m_count]
            batch = gather(ids, m_count)
            distinct = (batch != np.roll(batch, 1, axis=1)).any(axis=2)
            out = np.flatnonzero(~distinct.all(axis=1))
            for j in out.tolist():
                v = batch[j][distinct[j]]
                moved[int(ids[j])] = v
                by_size[len(v)] = np.append(by_size.get(len(v), np.zeros(0, np.int64)), ids[j])
            if len(out):
                by_size[m_count] = np.delete(ids, out)
        for m_count, ids in by_size.items():
            if m_count < 3 or not len(ids):
                continue
            batch = loc(gather(ids, m_count))
            feature = min(feature, _feature(batch.min(axis=1), batch.max(axis=1)))
            mats = pmat[ids]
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
        # exact triangles
        tv, tn, tmat, vsets = [], [], [], []
        for entry in tris:
            v, f, vn, m = entry[:4]
            v = v if len(entry) == 5 else loc(v)  # fans are already local
            if len(entry) == 4 and len(v):  # a mesh object (fans were counted as polygons)
                feature = min(feature, _feature(v.min(axis=0)[None], v.max(axis=0)[None]))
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
            corners, tri_ng = np.concatenate(tv), np.concatenate(tn)
            tri_vn, tri_mat = np.concatenate(vsets), np.concatenate(tmat)
        else:
            corners, tri_ng = np.zeros((0, 3, 3)), np.zeros((0, 3))
            tri_vn, tri_mat = np.zeros((0, 3, 3)), np.zeros(0, np.int64)
        return Primitives(
            pp, pn, plane_mat, corners, tri_ng, tri_vn, tri_mat, sc, sr, spheres[2], cb, axis,
            ch, r0, slope, cones[4], Polygons.build(concave), concave,
            np.array(concave_mat, np.int64), feature < F32_FEATURE,
        )  # fmt: skip
