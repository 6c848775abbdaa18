"""Deterministic sample positions inside pixels.

spp = 1 samples the pixel centre. spp > 1 stratifies the pixel into an m × n grid (m the
largest divisor of spp not above sqrt(spp)) and jitters each sample inside its cell with a
counter-based hash of (seed, row, column, sample, dimension), so a sample's position depends on
nothing but those numbers (pbrt-v4's rule: never on the tile).
"""

from __future__ import annotations

import math

import numpy as np

_M1 = np.uint32(0x7FEB352D)
_M2 = np.uint32(0x846CA68B)


def hash32(x: np.ndarray) -> np.ndarray:
    """Chris Wellons' lowbias32 integer hash, elementwise on uint32."""
    x = x.astype(np.uint32, copy=True)
    x ^= x >> np.uint32(16)
    x *= _M1
    x ^= x >> np.uint32(15)
    x *= _M2
    x ^= x >> np.uint32(16)
    return x


def uniform(seed: int, rows: np.ndarray, cols: np.ndarray, sample: np.ndarray, dim: int):
    """A float64 in [0, 1) for each (row, col, sample), from 24 hashed bits."""
    h = hash32(np.full(rows.shape, seed & 0xFFFFFFFF, dtype=np.uint32) ^ np.uint32(dim))
    h = hash32(h ^ rows.astype(np.uint32))
    h = hash32(h ^ cols.astype(np.uint32))
    h = hash32(h ^ sample.astype(np.uint32))
    return (h >> np.uint32(8)).astype(np.float64) * (1.0 / (1 << 24))


def strata(spp: int) -> tuple[int, int]:
    """(m, n) with m·n = spp and m the largest divisor of spp not above sqrt(spp)."""
    m = max(d for d in range(1, math.isqrt(spp) + 1) if spp % d == 0)
    return m, spp // m


def pixel_offsets(seed: int, spp: int, rows: np.ndarray, cols: np.ndarray):
    """Sample offsets (sx, sy) in [0, 1)², shape (npix, spp) each, for pixels (rows, cols)."""
    if spp == 1:
        half = np.full((rows.size, 1), 0.5)
        return half, half.copy()
    m, n = strata(spp)
    s = np.arange(spp, dtype=np.int64)
    r = np.repeat(rows.astype(np.int64), spp)
    c = np.repeat(cols.astype(np.int64), spp)
    ss = np.tile(s, rows.size)
    jx = uniform(seed, r, c, ss, 0).reshape(rows.size, spp)
    jy = uniform(seed, r, c, ss, 1).reshape(rows.size, spp)
    sx = ((s % m)[None, :] + jx) / m
    sy = ((s // m)[None, :] + jy) / n
    return sx, sy
