"""Spawning rays off a surface: where secondary and shadow rays start, and how far shadow rays
reach. The compiled kernel's fused shading (tracer/native) is handed these same constants.

Offsets are relative to the point's magnitude (Embree traces in float32) and, in the scene's
normalised space (tracer/world.py), to the scene's size: no acne at any scale.
"""

from __future__ import annotations

import numpy as np

from .vec import dot, max_abs

SPAWN_EPS = 2e-5  # origin offset along Ng, relative to max(1, |P'|) (normalised space)
SHADOW_BIAS = 1e-9  # occluders must lie this much (relative) short of the light


def spawn(p: np.ndarray, ng: np.ndarray, toward: np.ndarray, eps: float = SPAWN_EPS):
    """(origins, outward) of rays leaving points p (k, 3) of surfaces with geometric normals ng
    in directions `toward`: p pushed off its surface along ng, to the side the ray travels;
    outward is True where that is ng's side."""
    outward = dot(ng, toward) >= 0.0
    side = np.where(outward, eps, -eps) * np.maximum(1.0, max_abs(p))
    return p + side[:, None] * ng, outward
