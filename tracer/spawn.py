"""Spawning rays off a surface: where secondary and shadow rays start, and how far shadow rays
reach. The compiled kernel's fused shading (tracer/native) is handed the same per-hit offsets.

Each hit carries its own offset (`offsets`, computed in tracer/surfaces.py), from what its point's
rounding error is relative to, not from the scene's size:

- surfaces tested in float64 from the float64 ray (spheres, cones, planes, polygons, and every
  triangle of a scene whose triangles are float64 user geometry, tracer/world.py): SPAWN_REL of
  M = max|o| + t + max|P| + the primitive's own magnitude (a radius, its plane's point). The hit
  point o + t·d is float64 to a few roundings of M (the stable quadratics and the plane
  parameter lose no more, and tracer/whitted.py keeps secondary directions unit so that the
  error does not grow bounce after bounce), and SPAWN_REL = 2^-44 (5.7e-14) is 512 roundings: a
  0.3-wide scene on a sphere of radius 1e7 is spawned from 1e-6 away, not 200.
- triangles Embree intersects in float32 (ordinary scenes): Embree decides which triangle a
  spawned ray meets from the float32-rounded ray, so the offset must clear float32 rounding in
  the normalised space: SPAWN_EPS of max(1, max|P'|), as before.
"""

from __future__ import annotations

import numpy as np

from .vec import dot, max_abs

SPAWN_EPS = 2e-5  # Embree's float32 triangles: origin offset along Ng, relative to max(1, |P'|)
SPAWN_REL = 2.0**-44  # float64-tested surfaces: relative to the hit's magnitude M
SHADOW_BIAS = 1e-9  # occluders must lie this much (relative) short of the light


def offsets(o: np.ndarray, t: np.ndarray, p: np.ndarray, size: np.ndarray,
            float32: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
    """(k,) spawn offsets of hits p = o + t·d of primitives of magnitude `size` (module
    docstring); `float32` marks the hits on Embree's float32 triangles."""
    off = SPAWN_REL * (((max_abs(o) + t) + max_abs(p)) + size)
    if float32 is not None and float32.any():
        off = np.where(float32, SPAWN_EPS * np.maximum(1.0, max_abs(p)), off)
    return off


def spawn(p: np.ndarray, ng: np.ndarray, toward: np.ndarray, off: np.ndarray):
    """(origins, outward) of rays leaving points p (k, 3) of surfaces with geometric normals ng
    in directions `toward`: p pushed off its surface by `off` (k,) along ng, to the side the ray
    travels; outward is True where that is ng's side."""
    outward = dot(ng, toward) >= 0.0
    side = np.where(outward, off, -off)
    return p + side[:, None] * ng, outward
