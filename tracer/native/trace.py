"""The depth loop and camera rays in the kernel (trace.c, camera.c): their tables and calls.

`TraceTable` holds what the depth loop reads beyond the hits stage's own tables (materials,
each kind's materials, vertex normals, background, the checker's map to world space);
tracer/whitted.py builds it from a World. The offsets functions are tracer/sampling.py's
pixel_offsets and progressive_offsets computed in C (bit for bit: tests/tracer/test_trace.py).
"""

from __future__ import annotations

import ctypes

import numpy as np

from . import load

_FIELDS = ("color", "kr", "kt", "ior", "checker", "checker_color", "checker_size",
           "plane_mat", "tri_mat", "sph_mat", "cone_mat", "poly_mat", "tri_vn", "background",
           "centre")  # fmt: skip


class _Trace(ctypes.Structure):
    """trace.h's Trace, field for field."""

    _fields_ = [(name, ctypes.c_void_p) for name in _FIELDS] + [
        ("scale", ctypes.c_double),
        ("max_depth", ctypes.c_int64),
    ]


class TraceTable:
    """trace.h's Trace for one scene; the arrays it points into are kept here."""

    def __init__(self, *, scale: float, max_depth: int, checker: np.ndarray, **arrays):
        ints = {"plane_mat", "tri_mat", "sph_mat", "cone_mat", "poly_mat"}
        keep = {name: np.ascontiguousarray(a, np.int64 if name in ints else np.float64)
                for name, a in arrays.items()}  # fmt: skip
        keep["checker"] = np.ascontiguousarray(checker, np.uint8)
        self.arrays = keep
        self.struct = _Trace(**{name: keep[name].ctypes.data for name in _FIELDS},
                             scale=float(scale), max_depth=int(max_depth))  # fmt: skip


def _ptr(a: np.ndarray) -> int:
    return a.ctypes.data


def pixel_offsets(seed: int, spp: int, m: int, n: int, rows: np.ndarray, cols: np.ndarray):
    """sampling.pixel_offsets for spp > 1 on the m × n strata: (sx, sy), (npix, spp) each."""
    rows, cols = np.ascontiguousarray(rows, np.int64), np.ascontiguousarray(cols, np.int64)
    sx, sy = np.empty((rows.size, spp)), np.empty((rows.size, spp))
    load().rf_pixel_offsets(seed & 0xFFFFFFFF, spp, m, n, rows.size, _ptr(rows), _ptr(cols),
                            _ptr(sx), _ptr(sy))  # fmt: skip
    return sx, sy


def progressive_offsets(seed: int, rows: np.ndarray, cols: np.ndarray, first: int, count: int):
    """sampling.progressive_offsets: (sx, sy), (npix, count) each."""
    rows, cols = np.ascontiguousarray(rows, np.int64), np.ascontiguousarray(cols, np.int64)
    sx, sy = np.empty((rows.size, count)), np.empty((rows.size, count))
    load().rf_progressive_offsets(seed & 0xFFFFFFFF, first, count, rows.size, _ptr(rows),
                                  _ptr(cols), _ptr(sx), _ptr(sy))  # fmt: skip
    return sx, sy
