"""Row-wise 3-vector helpers for (n, 3) float64 arrays.

Written component by component (never einsum/matmul over the ray axis) so every row is computed by
the same sequence of IEEE operations whatever the batch size: images must not depend on tiling.
"""

from __future__ import annotations

import numpy as np


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n, 3) · (n, 3) → (n,)."""
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def norm(a: np.ndarray) -> np.ndarray:
    return np.sqrt(dot(a, a))


def normalize(a: np.ndarray) -> np.ndarray:
    """Unit rows; zero rows stay zero."""
    n = norm(a)
    n[n == 0.0] = 1.0
    return a / n[:, None]


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def max_abs(a: np.ndarray) -> np.ndarray:
    """Largest |component| of each row: the magnitude float32 precision is relative to."""
    return np.maximum(np.maximum(np.abs(a[:, 0]), np.abs(a[:, 1])), np.abs(a[:, 2]))


def take(a: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """a[idx] along the first axis: np.take is ~5× faster than fancy indexing on (n, 3)."""
    return a.take(idx, axis=0)


def keep(mask: np.ndarray, *arrays: np.ndarray):
    """a[mask] for each array (np.compress: 2-4× faster than boolean indexing)."""
    if len(arrays) == 1:
        return arrays[0].compress(mask, axis=0)
    return tuple([a.compress(mask, axis=0) for a in arrays])
