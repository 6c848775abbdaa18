"""Exact ray/sphere intersection (the seeds' quadratic, in a numerically stable form)."""

from __future__ import annotations

import numpy as np

from ..vec import dot


def intersect(
    center: np.ndarray, radius: np.ndarray, o: np.ndarray, d: np.ndarray, tmin: float = 0.0
) -> np.ndarray:
    """Smallest root t > tmin of |o + t·d − center| = radius for unit d; inf where there is none.

    center (k, 3), radius (k,), o (k, 3), d (k, 3): one sphere per ray. With A = 1 the seeds'
    quadratic is t² + 2bt + c = 0; the discriminant is taken as r² − |oc − b·d|² (no cancellation
    for distant rays) and the roots as q and c/q (Ray Tracing Gems, ch. 7), so tangent rays and far
    rays keep their precision. The five cases of the seeds' slide: two roots ahead (the near one),
    tangent (one double root), both behind (none), origin inside (the far root), miss (none).
    """
    oc = o - center
    b = dot(oc, d)
    f = oc - b[:, None] * d
    r2 = radius * radius
    disc = r2 - dot(f, f)
    c = dot(oc, oc) - r2
    hit = disc >= 0.0
    s = np.sqrt(np.where(hit, disc, 0.0))
    q = -b - np.copysign(s, b)
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = np.where(q != 0.0, c / q, 0.0)
    t1 = q
    near = np.minimum(t0, t1)
    far = np.maximum(t0, t1)
    t = np.where(near > tmin, near, np.where(far > tmin, far, np.inf))
    return np.where(hit, t, np.inf)


def normal(center: np.ndarray, radius: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Outward unit normal (p − center) / |p − center|, (k, 3). Divided by its own length, not
    by the radius: a hit point off the sphere by its rounding would otherwise give a normal
    longer or shorter than 1 by as much, a reflected direction as far from unit, and (the
    intersection tests take d to be unit) the next hit further off: inside a mirror sphere that
    grew ×13 a bounce, to 2e-9 of the radius after six (measured)."""
    v = p - center
    return v / np.sqrt(dot(v, v))[:, None]
