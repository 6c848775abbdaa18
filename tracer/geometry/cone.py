"""Exact ray/cone intersection: open (no caps), truncated, a cylinder when the radii are equal."""

from __future__ import annotations

import numpy as np

from ..vec import dot


def intersect(
    base: np.ndarray,
    axis: np.ndarray,
    height: np.ndarray,
    r0: np.ndarray,
    slope: np.ndarray,
    o: np.ndarray,
    d: np.ndarray,
    tmin: float = 0.0,
) -> np.ndarray:
    """Smallest t > tmin where ray k meets cone k between its base and apex; inf otherwise.

    base (k, 3), unit axis (k, 3), height (k,) = |apex − base|, r0 (k,) base radius, slope (k,) =
    (apex_radius − base_radius) / height. A point at axial distance s lies on the surface when its
    distance to the axis is r0 + slope·s, which gives a quadratic in t solved in the stable q form.
    """
    w = o - base
    ws = dot(w, axis)
    ds = dot(d, axis)
    wp = w - ws[:, None] * axis
    dp = d - ds[:, None] * axis
    rw = r0 + slope * ws
    a = dot(dp, dp) - slope * slope * ds * ds
    b = dot(wp, dp) - slope * rw * ds  # half of the linear coefficient
    c = dot(wp, wp) - rw * rw
    disc = b * b - a * c
    s = np.sqrt(np.maximum(disc, 0.0))
    q = -(b + np.copysign(s, b))
    with np.errstate(divide="ignore", invalid="ignore"):
        linear = np.abs(a) < 1e-14  # ray parallel to a generator line: one root −c / 2b
        t0 = np.where(linear, -c / (2.0 * b), q / a)
        t1 = np.where(linear, np.inf, c / q)
    t0 = np.where(np.isfinite(t0), t0, np.inf)
    t1 = np.where(np.isfinite(t1), t1, np.inf)
    near = np.minimum(t0, t1)
    far = np.maximum(t0, t1)
    best = np.full(o.shape[0], np.inf)
    for cand in (far, near):  # near last so it wins when both are valid
        sa = ws + cand * ds
        ok = (cand > tmin) & (sa >= 0.0) & (sa <= height) & np.isfinite(cand)
        best = np.where(ok, cand, best)
    return np.where((disc >= 0.0) | linear, best, np.inf)


def normal(base, axis, slope, r0, p) -> np.ndarray:
    """Outward unit normal at surface points p (k, 3): radial part tilted by the slope."""
    w = p - base
    s = dot(w, axis)
    radial = w - s[:, None] * axis
    rl = np.sqrt(dot(radial, radial))
    rl[rl == 0.0] = 1.0
    nrm = radial / rl[:, None] - slope[:, None] * axis
    return nrm / np.sqrt(dot(nrm, nrm))[:, None]
