"""The seeds' pinhole camera (eye, u, v, n), exactly as scene-v1 defines it."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def _unit(a: np.ndarray) -> np.ndarray:
    return a / math.sqrt(float(a @ a))


@dataclass(frozen=True)
class Camera:
    eye: np.ndarray  # (3,) float64, in the space the rays are traced in
    u: np.ndarray  # right
    v: np.ndarray  # up
    n: np.ndarray  # backwards (eye − look_at)
    half_w: float  # W = H · width / height
    half_h: float  # H = tan(fov_y / 2)
    width: int
    height: int

    @classmethod
    def build(cls, eye, look_at, up, fov_y_deg: float, width: int, height: int) -> Camera:
        eye = np.asarray(eye, dtype=np.float64)
        n = _unit(eye - np.asarray(look_at, dtype=np.float64))
        u = _unit(np.cross(np.asarray(up, dtype=np.float64), n))
        v = np.cross(n, u)
        half_h = math.tan(math.radians(fov_y_deg) / 2.0)
        return cls(eye, u, v, n, half_h * width / height, half_h, width, height)

    def as_array(self) -> np.ndarray:
        """(16,) float64: eye, u, v, n, half_w, half_h, width, height (the kernel's camera)."""
        return np.concatenate([self.eye, self.u, self.v, self.n,
                               [self.half_w, self.half_h, self.width, self.height]])  # fmt: skip

    def directions(self, rows: np.ndarray, cols: np.ndarray, sx: np.ndarray, sy: np.ndarray):
        """Unit directions (k, 3) for samples at offsets (sx, sy) in pixels (rows, cols)."""
        a = -self.half_w + 2.0 * self.half_w * (cols + sx) / self.width
        b = self.half_h - 2.0 * self.half_h * (rows + sy) / self.height
        d = np.empty((a.size, 3))
        for k in range(3):
            d[:, k] = a * self.u[k] + b * self.v[k] - self.n[k]
        length = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2])
        return d / length[:, None]
