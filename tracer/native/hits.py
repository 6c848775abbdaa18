"""Geometry whose closest-hit and occlusion queries run in the compiled kernel (kernel.c).

Same tables, same answers as tracer/intersect.py's Geometry (the numpy hull walk), from one
Embree scene holding the exact triangles and every analytic primitive as user geometry: no hulls,
no walk, no neighbour lists. Planes (a handful of infinite surfaces) are tested before Embree.
"""

from __future__ import annotations

import ctypes
import time
import weakref

import numpy as np

from ..intersect import Geometry, Hits

# user-geometry boxes grow by this much, relative to max(1, |coordinate|) (normalised units), so
# that Embree's float32 box tests never cut a ray the float64 test would hit: the ray Embree sees
# is the float64 one rounded (~6e-8 relative), far below this
BOX_PAD = 1e-5


class _Tables(ctypes.Structure):
    """kernel.c's Tables, field for field."""

    _fields_ = [
        (name, ctypes.c_int64) for name in ("n_plane", "n_tri", "n_sph", "n_cone", "n_poly")
    ] + [
        (name, ctypes.c_void_p)
        for name in (
            "plane_p", "plane_n", "tri_v0", "tri_ng", "tri_vertices", "sph_c", "sph_r",
            "cone_b", "cone_a", "cone_h", "cone_r0", "cone_s", "poly_n", "poly_p", "poly_axes",
            "ua", "va", "ub", "vb", "slab_v0", "slab_h", "slab_n", "slab_base", "slab_start",
            "slab_edge", "sph_box", "cone_box", "poly_box",
        )
    ]  # fmt: skip


class _Shading(ctypes.Structure):
    """kernel.c's Shading, field for field."""

    _fields_ = [
        (name, ctypes.c_void_p)
        for name in ("ka", "kd", "ks", "shininess", "ambient", "light_pos", "light_color")
    ] + [("n_lights", ctypes.c_int64), ("spawn_eps", ctypes.c_double),
         ("shadow_reach", ctypes.c_double)]  # fmt: skip


def boxes(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(k, 8) float32 rows lo xyz, 0, hi xyz, 0 (Embree's RTCBounds), padded by BOX_PAD and
    rounded outward to float32."""
    pad = BOX_PAD * np.maximum(1.0, np.maximum(np.abs(lo), np.abs(hi)).max(axis=1, initial=0.0))
    out = np.zeros((len(lo), 8), np.float32)
    out[:, 0:3] = np.nextafter((lo - pad[:, None]).astype(np.float32), np.float32(-np.inf))
    out[:, 4:7] = np.nextafter((hi + pad[:, None]).astype(np.float32), np.float32(np.inf))
    return out


def cone_boxes(base, axis, height, r0, slope) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of open cones: the union of the boxes of their two end circles."""
    apex = base + height[:, None] * axis
    r1 = r0 + slope * height
    across = np.sqrt(np.maximum(0.0, 1.0 - axis * axis))  # a unit circle's half-extent per axis
    e0, e1 = r0[:, None] * across, r1[:, None] * across
    return np.minimum(base - e0, apex - e1), np.maximum(base + e0, apex + e1)


class NativeGeometry(Geometry):
    """Geometry answered by kernel.c. Build with `NativeGeometry.build(geo, lib, corners,
    polygons)` from a Geometry holding the tables (no hulls)."""

    _lib = None
    _world = None
    _keep: tuple = ()
    _shading: tuple | None = None  # (weakref to the World, its _Shading, the arrays it points to)

    @classmethod
    def build(cls, geo: Geometry, lib, corners: np.ndarray, polygons: list) -> NativeGeometry:
        """corners (T, 3, 3): the exact triangles; polygons: the non-convex polygons' vertex
        arrays (for their boxes), all in normalised space."""
        self = cls(**{f: getattr(geo, f) for f in geo.__dataclass_fields__})
        self._lib = lib
        f64, i64 = _c64, _i64
        p = self.polys
        if polygons:
            plo = np.array([v.min(axis=0) for v in polygons])
            phi = np.array([v.max(axis=0) for v in polygons])
        else:
            plo = phi = np.zeros((0, 3))
        keep = dict(
            plane_p=f64(self.plane_point), plane_n=f64(self.plane_normal),
            tri_v0=f64(self.tri_v0), tri_ng=f64(self.tri_ng),
            tri_vertices=np.ascontiguousarray(corners.reshape(-1, 3), np.float32),
            sph_c=f64(self.sph_center), sph_r=f64(self.sph_radius),
            cone_b=f64(self.cone_base), cone_a=f64(self.cone_axis), cone_h=f64(self.cone_height),
            cone_r0=f64(self.cone_r0), cone_s=f64(self.cone_slope),
            poly_n=f64(p.normal), poly_p=f64(p.point), poly_axes=i64(p.axes),
            ua=f64(p.ua), va=f64(p.va), ub=f64(p.ub), vb=f64(p.vb),
            slab_v0=f64(p.slab_v0), slab_h=f64(p.slab_h), slab_n=i64(p.slab_n),
            slab_base=i64(p.slab_base), slab_start=i64(p.slab_start), slab_edge=i64(p.slab_edge),
            sph_box=boxes(self.sph_center - self.sph_radius[:, None],
                          self.sph_center + self.sph_radius[:, None]),
            cone_box=boxes(*cone_boxes(self.cone_base, self.cone_axis, self.cone_height,
                                       self.cone_r0, self.cone_slope)),
            poly_box=boxes(plo, phi),
        )  # fmt: skip
        tables = _Tables(
            len(self.plane_point), len(self.tri_v0), self.n_spheres, self.n_cones,
            len(p.edge_count),
            **{name: a.ctypes.data for name, a in keep.items()},
        )  # fmt: skip
        self._keep = (keep, tables)
        self._world = lib.rf_world_new(ctypes.byref(tables), None)
        if not self._world:
            raise RuntimeError("Embree could not create a device for the native kernel")
        err = lib.rf_world_error(self._world)
        if err:
            raise RuntimeError(f"Embree error {err} while building the native kernel's scene")
        return self

    def __del__(self):
        if self._world and self._lib is not None:
            self._lib.rf_world_free(self._world)
            self._world = None

    def commit(self) -> None:
        """The BVH is built in build()."""

    def closest(
        self, o: np.ndarray, d: np.ndarray, origin: np.ndarray, outward: np.ndarray | None = None
    ) -> Hits:
        """As Geometry.closest."""
        n = len(o)
        if self.record is not None:
            self.record.append(("closest", o.astype(np.float32), d.astype(np.float32), None))
        h = Hits(*(np.empty(n, t) for t in (np.float64, np.int8, np.int64, np.float64, np.float64)))
        o, d, origin = _c64(o), _c64(d), _i64(origin)
        out = None if outward is None else np.ascontiguousarray(outward, np.bool_)
        start = time.perf_counter()
        tests = self._lib.rf_closest(
            self._world, n, o.ctypes.data, d.ctypes.data, origin.ctypes.data,
            None if out is None else out.ctypes.data, h.t.ctypes.data, h.kind.ctypes.data,
            h.idx.ctypes.data, h.u.ctypes.data, h.v.ctypes.data,
        )  # fmt: skip
        self._count(n, tests, start)
        return h

    def occluded(
        self,
        o: np.ndarray,
        d: np.ndarray,
        dist: np.ndarray,
        origin: np.ndarray,
        outward: np.ndarray | None = None,
        light: np.ndarray | None = None,
    ) -> np.ndarray:
        """As Geometry.occluded (`light` is not needed here)."""
        n = len(o)
        if self.record is not None:
            self.record.append(("occluded", o.astype(np.float32), d.astype(np.float32),
                                dist.astype(np.float32)))  # fmt: skip
        blocked = np.empty(n, bool)
        o, d, dist = _c64(o), _c64(d), _c64(dist)
        origin = _i64(origin)
        out = None if outward is None else np.ascontiguousarray(outward, np.bool_)
        start = time.perf_counter()
        tests = self._lib.rf_occluded(
            self._world, n, o.ctypes.data, d.ctypes.data, dist.ctypes.data, origin.ctypes.data,
            None if out is None else out.ctypes.data, blocked.ctypes.data,
        )  # fmt: skip
        self._count(n, tests, start)
        return blocked

    def shade(self, world, s, n: np.ndarray, d: np.ndarray, color: np.ndarray, stats: dict):
        """shading.local, fused in the kernel (its shadow rays cast from C): the same operations
        in the same order, but pow is libm's, which numpy's `**` may differ from in the last
        bit. Not used while rays are being recorded (self.record), which needs the shadow rays
        as arrays."""
        if self._shading is None or self._shading[0]() is not world:
            self._shading = (weakref.ref(world), *_shading_tables(world))
        table = self._shading[1]
        k = len(s.p)
        out = np.empty((k, 3))
        tests = ctypes.c_int64(0)
        c64, i64 = _c64, _i64
        start = time.perf_counter()
        shadows = self._lib.rf_local(
            self._world, ctypes.byref(table), k, c64(s.p).ctypes.data, c64(s.ng).ctypes.data,
            c64(n).ctypes.data, c64(d).ctypes.data, c64(color).ctypes.data,
            i64(s.mat).ctypes.data, i64(s.prim).ctypes.data, out.ctypes.data, ctypes.byref(tests),
        )  # fmt: skip
        self._count(shadows, tests.value, start)
        stats["shadow"] += shadows
        return out

    def _count(self, n: int, tests: int, start: float) -> None:
        c = self.counters
        c.embree_s += time.perf_counter() - start
        c.embree_rays += n
        c.hull_tests += int(tests)


def _shading_tables(world) -> tuple:
    """(kernel.c's Shading for this World, the arrays it points to: keep them alive)."""
    from ..shading import SHADOW_BIAS
    from ..world import SPAWN_EPS

    m = world.materials
    arrays = [_c64(a) for a in (m.ka, m.kd, m.ks, m.shininess, world.ambient,
                                world.light_pos.reshape(-1, 3),
                                world.light_color.reshape(-1, 3))]  # fmt: skip
    table = _Shading(*(a.ctypes.data for a in arrays), len(arrays[5]), SPAWN_EPS,
                     1.0 - SHADOW_BIAS)  # fmt: skip
    return table, arrays


def _c64(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, np.float64)


def _i64(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, np.int64)
