"""Exact float64 ray/triangle intersection (Möller–Trumbore): the reference for the triangles
Embree traverses in float32 (the kernel keeps Embree's answer of which triangle, and refines its
t in float64 on the triangle's plane); the tests' brute-force oracle uses it."""

from __future__ import annotations

import numpy as np

from ..vec import dot


def intersect(corners: np.ndarray, o: np.ndarray, d: np.ndarray):
    """(t, u, v) of rays o + t·d against triangles corners (n, 3, 3), pairwise; t = inf where a
    ray misses. u, v are the barycentrics of corners 1 and 2, as Embree reports them."""
    v0 = corners[:, 0]
    e1 = corners[:, 1] - v0
    e2 = corners[:, 2] - v0
    p = np.cross(d, e2)
    det = dot(e1, p)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        s = o - v0
        u = dot(s, p) * inv
        q = np.cross(s, e1)
        v = dot(d, q) * inv
        t = dot(e2, q) * inv
    hit = (det != 0.0) & (u >= 0.0) & (v >= 0.0) & (u + v <= 1.0) & (t > 0.0)
    return np.where(hit, t, np.inf), np.where(hit, u, 0.0), np.where(hit, v, 0.0)
