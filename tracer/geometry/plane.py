"""Exact ray/plane intersection (the seeds' t = −(N·Ro + D) / (N·Rd))."""

from __future__ import annotations

import numpy as np


def intersect(
    point: np.ndarray, normal: np.ndarray, o: np.ndarray, d: np.ndarray, tmin: float = 0.0
) -> np.ndarray:
    """t > tmin where o + t·d meets the plane through point (3,) with normal (3,); inf otherwise.

    Parallel rays (N·Rd = 0) and planes behind the origin (t <= tmin) give inf.
    """
    denom = d[:, 0] * normal[0] + d[:, 1] * normal[1] + d[:, 2] * normal[2]
    w = point - o
    num = w[:, 0] * normal[0] + w[:, 1] * normal[1] + w[:, 2] * normal[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = num / denom
    return np.where((denom != 0.0) & (t > tmin), t, np.inf)
