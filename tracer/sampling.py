"""Deterministic sample positions inside pixels.

spp = 1 samples the pixel centre. spp > 1 stratifies the pixel into an m × n grid (m the
largest divisor of spp not above sqrt(spp)) and jitters each sample inside its cell with a
counter-based hash of (seed, row, column, sample, dimension), so a sample's position depends on
nothing but those numbers (pbrt-v4's rule: never on the tile).
"""

from __future__ import annotations

import math

import numpy as np

from .native import trace as native_trace

# samples traced together: each pass's fixed cost is shared; it bounds memory and never changes
# the result
BATCH_SAMPLES = 16_384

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
    """Sample offsets (sx, sy) in [0, 1)², shape (npix, spp) each, for pixels (rows, cols):
    pixel_offsets_arrays computed in the kernel (tracer/native/camera.c), bit for bit."""
    if spp == 1:
        half = np.full((rows.size, 1), 0.5)
        return half, half.copy()
    return native_trace.pixel_offsets(seed, spp, *strata(spp), rows, cols)


def pixel_offsets_arrays(seed: int, spp: int, rows: np.ndarray, cols: np.ndarray):
    """pixel_offsets as numpy passes (the reference the kernel's is tested against)."""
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


# -- progressive samples for adaptive sampling -----------------------------------------------------
_OWEN = (np.uint32(0x3D20ADEA), np.uint32(0x05526C56), np.uint32(0x53A22864))
_SOBOL_SALT = np.uint32(0x5B0B01D5)  # keeps the scramble seeds apart from uniform()'s hashes
_SWAPS = [(np.uint32(s), np.uint32(m)) for s, m in
          ((1, 0x55555555), (2, 0x33333333), (4, 0x0F0F0F0F), (8, 0x00FF00FF))]  # fmt: skip


def _sobol_matrix() -> np.ndarray:
    """Direction numbers of Sobol's second dimension, v_0 = 2^31, v_j = v_{j-1} ^ (v_{j-1} >> 1),
    (32,) uint32 (the first dimension is the van der Corput sequence, the bit-reversed index)."""
    v = [1 << 31]
    for _ in range(31):
        v.append(v[-1] ^ (v[-1] >> 1))
    return np.array(v, dtype=np.uint32)


_SOBOL_V = _sobol_matrix()


def reverse_bits(x: np.ndarray) -> np.ndarray:
    """Bit-reversal of uint32 values (bit 0 ↔ bit 31), elementwise."""
    x = x.astype(np.uint32, copy=True)
    for shift, mask in _SWAPS:
        x = ((x >> shift) & mask) | ((x & mask) << shift)
    return (x >> np.uint32(16)) | (x << np.uint32(16))


def owen_scramble(x: np.ndarray, seed: np.ndarray) -> np.ndarray:
    """Hash-based Owen scrambling of 32-bit fixed-point values (Burley 2020; pbrt-v4's
    FastOwenScrambler): each bit is flipped by a hash of the bits above it, so a (0, m, 2)-net
    stays one."""
    v = reverse_bits(x)
    v ^= v * _OWEN[0]
    v += seed.astype(np.uint32)
    v *= (seed.astype(np.uint32) >> np.uint32(16)) | np.uint32(1)
    v ^= v * _OWEN[1]
    v ^= v * _OWEN[2]
    return reverse_bits(v)


def sobol_2d(index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The first two Sobol' dimensions of sample indices (uint32 fixed point, 32 fractional bits):
    every aligned run of 2^k points (the first 2^k in particular) is a (0, k, 2)-net."""
    i = index.astype(np.uint32)
    y = np.zeros(i.shape, dtype=np.uint32)
    top = int(i.max(initial=0)).bit_length()
    for j in range(top):
        y ^= ((i >> np.uint32(j)) & np.uint32(1)) * _SOBOL_V[j]
    return reverse_bits(i), y


def progressive_offsets(
    seed: int, rows: np.ndarray, cols: np.ndarray, first: int, count: int
) -> tuple[np.ndarray, np.ndarray]:
    """progressive_offsets_arrays computed in the kernel (tracer/native/camera.c), bit for bit."""
    return native_trace.progressive_offsets(seed, rows, cols, first, count)


def progressive_offsets_arrays(
    seed: int, rows: np.ndarray, cols: np.ndarray, first: int, count: int
) -> tuple[np.ndarray, np.ndarray]:
    """Offsets (sx, sy) in [0, 1)², shape (npix, count) each, of samples first .. first+count−1
    of pixels (rows, cols): Owen-scrambled 2-D Sobol' points, scrambled per pixel and axis by a
    hash of (seed, row, column, axis). Each sample depends only on (seed, row, column, index), and
    any 2^k first samples of a pixel are stratified in every 2^a × 2^b grid with a + b = k, so a
    pixel can be refined by appending samples (adaptive sampling, tracer/adaptive.py)."""
    n = rows.size
    idx = np.tile(np.arange(first, first + count, dtype=np.int64), n).astype(np.uint32)
    r = np.repeat(rows.astype(np.int64), count).astype(np.uint32)
    c = np.repeat(cols.astype(np.int64), count).astype(np.uint32)
    x, y = sobol_2d(idx)
    out = []
    for axis, v in enumerate((x, y)):
        h = hash32(np.full(r.shape, seed & 0xFFFFFFFF, dtype=np.uint32) ^ _SOBOL_SALT)
        h = hash32(h ^ np.uint32(axis))
        h = hash32(h ^ r)
        h = hash32(h ^ c)
        s = owen_scramble(v, h)
        out.append(((s >> np.uint32(8)).astype(np.float64) * (1.0 / (1 << 24))).reshape(n, count))
    return out[0], out[1]
