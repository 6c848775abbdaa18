"""The hits stage (tracer/hits.py's interface) answered by the compiled kernel (kernel.c).

One Embree 4 scene holds the exact triangles (Embree's float32 ones, or float64 user geometry
where the scene needs it: Primitives.tri_float64) and every sphere, cone and non-convex polygon
as user geometry, intersected in float64 by the operations of tracer/geometry/*.py in the same
order; triangle hits are refined in float64 on the triangle's plane; planes (a handful of
infinite surfaces) are tested in C before Embree. The kernel also runs local shading fused, its
shadow rays cast from C (`NativeHits.shade`), from the tables tracer/shading.py builds with
`shading_table`, and the whole depth loop (`NativeHits.trace`, `trace_camera`: trace.c,
camera.c) from those and tracer/native/trace.py's TraceTable: the kernel never sees a World.
"""

from __future__ import annotations

import ctypes
import time

import numpy as np

from ..hits import Counters, Hits, Primitives
from . import load

# user-geometry boxes grow by this much, relative to max(1, |coordinate|) (normalised units), so
# that Embree's float32 box tests never cut a ray the float64 test would hit: the ray Embree sees
# is the float64 one rounded (~6e-8 relative), far below this
BOX_PAD = 1e-5


class _Tables(ctypes.Structure):
    """kernel.c's Tables, field for field."""

    _fields_ = [
        (name, ctypes.c_int64)
        for name in ("n_plane", "n_tri", "n_sph", "n_cone", "n_poly", "tri_float64")
    ] + [
        (name, ctypes.c_void_p)
        for name in (
            "plane_p", "plane_n", "tri_v0", "tri_ng", "tri_vertices", "sph_c", "sph_r",
            "cone_b", "cone_a", "cone_h", "cone_r0", "cone_s", "poly_n", "poly_p", "poly_axes",
            "ua", "va", "ub", "vb", "slab_v0", "slab_h", "slab_n", "slab_base", "slab_start",
            "slab_edge", "sph_box", "cone_box", "poly_box", "tri_box", "tri_v1", "tri_v2",
        )
    ]  # fmt: skip


class _Shading(ctypes.Structure):
    """kernel.c's Shading, field for field."""

    _fields_ = [
        (name, ctypes.c_void_p)
        for name in ("ka", "kd", "ks", "shininess", "ambient", "light_pos", "light_color")
    ] + [("n_lights", ctypes.c_int64), ("shadow_reach", ctypes.c_double)]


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


class NativeHits:
    """The compiled hits stage over one scene's primitives (`prims`, normalised space)."""

    def __init__(self, prims: Primitives):
        self.prims = prims
        self.counters = Counters()
        self.record: list | None = None  # when a list, every query's rays are appended (bench)
        self._lib = lib = load()
        f64, i64 = _c64, _i64
        p = prims.polys
        if prims.poly_vertices:
            plo = np.array([v.min(axis=0) for v in prims.poly_vertices])
            phi = np.array([v.max(axis=0) for v in prims.poly_vertices])
        else:
            plo = phi = np.zeros((0, 3))
        sc, sr = prims.sph_center, prims.sph_radius
        keep = dict(
            plane_p=f64(prims.plane_point), plane_n=f64(prims.plane_normal),
            tri_v0=f64(prims.tri_corners[:, 0]), tri_ng=f64(prims.tri_ng),
            tri_vertices=np.ascontiguousarray(prims.tri_corners.reshape(-1, 3), np.float32),
            sph_c=f64(sc), sph_r=f64(sr),
            cone_b=f64(prims.cone_base), cone_a=f64(prims.cone_axis),
            cone_h=f64(prims.cone_height), cone_r0=f64(prims.cone_r0),
            cone_s=f64(prims.cone_slope),
            poly_n=f64(p.normal), poly_p=f64(p.point), poly_axes=i64(p.axes),
            ua=f64(p.ua), va=f64(p.va), ub=f64(p.ub), vb=f64(p.vb),
            slab_v0=f64(p.slab_v0), slab_h=f64(p.slab_h), slab_n=i64(p.slab_n),
            slab_base=i64(p.slab_base), slab_start=i64(p.slab_start), slab_edge=i64(p.slab_edge),
            sph_box=boxes(sc - sr[:, None], sc + sr[:, None]),
            cone_box=boxes(*cone_boxes(prims.cone_base, prims.cone_axis, prims.cone_height,
                                       prims.cone_r0, prims.cone_slope)),
            poly_box=boxes(plo, phi),
            tri_box=boxes(prims.tri_corners.min(axis=1), prims.tri_corners.max(axis=1)),
            tri_v1=f64(prims.tri_corners[:, 1]), tri_v2=f64(prims.tri_corners[:, 2]),
        )  # fmt: skip
        tables = _Tables(
            len(prims.plane_point), prims.n_triangles, prims.n_spheres, prims.n_cones,
            len(p.edge_count), int(prims.tri_float64),
            **{name: a.ctypes.data for name, a in keep.items()},
        )  # fmt: skip
        self._keep = (keep, tables)  # the kernel points into these arrays
        self._world = lib.rf_world_new(ctypes.byref(tables), None)
        if not self._world:
            raise RuntimeError("Embree could not create a device for the native kernel")
        err = lib.rf_world_error(self._world)
        if err:
            raise RuntimeError(f"Embree error {err} while building the native kernel's scene")

    def __del__(self):
        if getattr(self, "_world", None):
            self._lib.rf_world_free(self._world)
            self._world = None

    def closest(
        self, o: np.ndarray, d: np.ndarray, origin: np.ndarray, outward: np.ndarray | None = None
    ) -> Hits:
        """Nearest hit along unit rays o + t·d, t > 0 (tracer/hits.py)."""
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
    ) -> np.ndarray:
        """True where any surface lies on o + t·d for 0 < t < dist (tracer/hits.py)."""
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

    def shade(self, table: ShadingTable, s, n: np.ndarray, d: np.ndarray, color: np.ndarray,
              stats: dict) -> np.ndarray:  # fmt: skip
        """tracer/shading.py's local_arrays fused in the kernel, its shadow rays cast from C:
        the same operations in the same order, but pow is libm's, which numpy's `**` may differ
        from in the last bit. s: the hits' surfaces (p, ng, mat, prim); n: shading normals
        facing against d; color: surface colours. Adds the shadow rays to stats["shadow"]."""
        k = len(s.p)
        out = np.empty((k, 3))
        tests = ctypes.c_int64(0)
        c64, i64 = _c64, _i64
        start = time.perf_counter()
        shadows = self._lib.rf_local(
            self._world, ctypes.byref(table.struct), k, c64(s.p).ctypes.data,
            c64(s.ng).ctypes.data, c64(n).ctypes.data, c64(d).ctypes.data,
            c64(color).ctypes.data, i64(s.mat).ctypes.data, i64(s.prim).ctypes.data,
            c64(s.off).ctypes.data, out.ctypes.data, ctypes.byref(tests),
        )  # fmt: skip
        self._count(shadows, tests.value, start)
        stats["shadow"] += shadows
        return out

    def trace(self, shading: ShadingTable, table, o: np.ndarray, d: np.ndarray,
              min_weight: float, stats: dict) -> np.ndarray:  # fmt: skip
        """tracer/whitted.py's trace_arrays in the kernel (trace.c): radiance (n, 3) of unit rays
        o + t·d, the whole depth loop (hits, surfaces, fused shading, spawning) in one call;
        table: a tracer/native/trace.py TraceTable. Adds the rays traced to stats."""
        n = len(o)
        out = np.empty((n, 3))
        counts = np.zeros(6, np.int64)
        o, d = _c64(o), _c64(d)
        start = time.perf_counter()
        rc = self._lib.rf_trace(
            self._world, ctypes.byref(shading.struct), ctypes.byref(table.struct), n,
            o.ctypes.data, d.ctypes.data, float(min_weight), out.ctypes.data, counts.ctypes.data,
        )  # fmt: skip
        return self._traced(rc, counts, start, stats, out)

    def trace_camera(self, shading: ShadingTable, table, camera: np.ndarray, rows: np.ndarray,
                     cols: np.ndarray, sx: np.ndarray, sy: np.ndarray, min_weight: float,
                     stats: dict) -> np.ndarray:  # fmt: skip
        """trace() of the camera's rays (camera.c): samples at offsets sx, sy (k, spp) in pixels
        rows, cols (k,); camera: Camera.as_array(). Radiance (k·spp, 3), pixel by pixel."""
        rows, cols = _i64(rows), _i64(cols)
        sx, sy = _c64(sx), _c64(sy)
        k, spp = sx.shape
        out = np.empty((k * spp, 3))
        counts = np.zeros(6, np.int64)
        start = time.perf_counter()
        rc = self._lib.rf_trace_camera(
            self._world, ctypes.byref(shading.struct), ctypes.byref(table.struct),
            _c64(camera).ctypes.data, k, spp, rows.ctypes.data, cols.ctypes.data,
            sx.ctypes.data, sy.ctypes.data, float(min_weight), out.ctypes.data,
            counts.ctypes.data,
        )  # fmt: skip
        return self._traced(rc, counts, start, stats, out)

    def _traced(self, rc: int, counts: np.ndarray, start: float, stats: dict, out: np.ndarray):
        if rc != 0:
            raise MemoryError("the native kernel's depth loop ran out of memory")
        eye, shadow, reflected, refracted, rays, tests = (int(c) for c in counts)
        self._count(rays, tests, start)
        stats["eye"] += eye
        stats["shadow"] += shadow
        stats["reflected"] += reflected
        stats["refracted"] += refracted
        return out

    def _count(self, n: int, tests: int, start: float) -> None:
        c = self.counters
        c.embree_s += time.perf_counter() - start
        c.embree_rays += n
        c.prim_tests += int(tests)


class ShadingTable:
    """kernel.c's Shading for one scene: material columns, ambient, lights, shadow reach."""

    def __init__(self, ka, kd, ks, shininess, ambient, light_pos, light_color,
                 shadow_reach: float):  # fmt: skip
        self.arrays = [_c64(a) for a in (ka, kd, ks, shininess, ambient,
                                         np.reshape(light_pos, (-1, 3)),
                                         np.reshape(light_color, (-1, 3)))]  # fmt: skip
        self.struct = _Shading(*(a.ctypes.data for a in self.arrays), len(self.arrays[5]),
                               shadow_reach)  # fmt: skip


def _c64(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, np.float64)


def _i64(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, np.int64)
