"""The gather: a radiosity solution's H at any surface point, and the extensions' local terms.

H(p) is interpolated across patches with a smooth compact kernel: every patch i within 2·r_i of
p (r_i its radius: every point of a patch is within r_i of its centre, so its own patch always
counts) weighs (1 − (d/2r_i)²)² · ((n_i·n_p − ½)/½)² (normals of the same side of the same
surface agree; a wall meeting the floor does not mix in), on the side of the surface the ray
arrives from. The weights go to 0 smoothly at the kernel's edge, so the interpolated light has
no seams at patch boundaries. A point of a plane beyond the region its patches cover takes the
light of the plane's point nearest inside it (tracer/radiosity_patches.py).

Patches are found through a hash grid (`Gather`): each point looks in its own cell only.
"""

from __future__ import annotations

import numpy as np

from .caustics import caustic_light
from .hits import PLANE
from .radiosity import RadiositySolution
from .radiosity_patches import PLANE_MARGIN
from .vec import dot

QUERY_BLOCK = 4096
NORMAL_MIN = 0.5  # neighbours whose normal is within 60° of the point's


class Gather:
    """Interpolated H (module docstring) over one solution.

    A hash grid of cell the median kernel radius lists every patch in each cell its kernel's box
    overlaps, so that a point looks in its own cell only."""

    def __init__(self, sol: RadiositySolution):
        self.sol = sol
        n = len(sol)
        self.kernel = 2.0 * np.maximum(sol.radius, 1e-12)
        self.kernel2 = self.kernel * self.kernel
        self.cell = float(np.median(self.kernel)) if n else 1.0
        lo = np.floor((sol.centre - self.kernel[:, None]) / self.cell).astype(np.int64)
        hi = np.floor((sol.centre + self.kernel[:, None]) / self.cell).astype(np.int64)
        span = hi - lo + 1  # (N, 3) cells per axis
        per = span.prod(axis=1)
        patch = np.repeat(np.arange(n), per)
        j = np.arange(len(patch)) - np.repeat(np.cumsum(per) - per, per)  # index in the box
        sy, sz = span[patch, 1], span[patch, 2]
        ijk = lo[patch] + np.stack([j // (sy * sz), (j // sz) % sy, j % sz], axis=1)
        keys = self._keys(ijk) if n else np.zeros(0, np.int64)
        order = np.argsort(keys, kind="stable")
        self.patch = patch[order]
        self.ukeys, self.start, self.count = np.unique(keys[order], return_index=True,
                                                       return_counts=True)  # fmt: skip
        self.maxc = int(self.count.max()) if n else 0  # 0: no patches, no light

    @staticmethod
    def _keys(ijk: np.ndarray) -> np.ndarray:
        ijk = ijk + (1 << 20)
        return (ijk[..., 0] << 42) | (ijk[..., 1] << 21) | ijk[..., 2]

    def irradiance(self, p: np.ndarray, ng: np.ndarray, side: np.ndarray) -> np.ndarray:
        """H (k, 3) at points p with geometric normals ng, on `side` (0: ng's, 1: the back)."""
        out = np.zeros((len(p), 3))
        if not self.maxc:
            return out
        for a in range(0, len(p), QUERY_BLOCK):
            sl = slice(a, a + QUERY_BLOCK)
            out[sl] = self._block(p[sl], ng[sl], side[sl])
        return out

    def _block(self, p, ng, side):
        """The kernel sum over every (point, patch) pair of each point's cell, as flat arrays
        (no padding), added per point by bincount in a fixed order."""
        k = len(p)
        keys = self._keys(np.floor(p / self.cell).astype(np.int64))
        pos = np.minimum(np.searchsorted(self.ukeys, keys), len(self.ukeys) - 1)
        cnt = np.where(self.ukeys[pos] == keys, self.count[pos], 0)
        total = int(cnt.sum())
        if not total:
            return np.zeros((k, 3))
        first = np.cumsum(cnt) - cnt  # where each point's run starts among the pairs
        patch = self.patch[np.repeat(self.start[pos] - first, cnt) + np.arange(total)]
        query = np.repeat(np.arange(k), cnt)
        sol = self.sol
        d = sol.centre[patch] - p[query]
        q = (d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2]) / self.kernel2[patch]
        n = sol.normal[patch]
        g = ng[query]
        agree = n[:, 0] * g[:, 0] + n[:, 1] * g[:, 1] + n[:, 2] * g[:, 2]
        wn = np.clip((agree - NORMAL_MIN) / (1.0 - NORMAL_MIN), 0.0, 1.0)
        w = np.where(q < 1.0, (1.0 - np.minimum(q, 1.0)) ** 2 * (wn * wn), 0.0)
        wsum = np.bincount(query, w, minlength=k)
        h = sol.irradiance[patch, side[query]]  # (pairs, 3)
        out = np.stack([np.bincount(query, w * h[:, c], minlength=k) for c in range(3)], 1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(wsum[:, None] > 0.0, out / wsum[:, None], 0.0)


def plane_fallback(gather: Gather, p: np.ndarray, point: np.ndarray, normal: np.ndarray):
    """Points p (k, 3) of planes (point, normal (k, 3)) moved into the region the planes' patches
    cover: clamped to its cube, then back onto their planes (twice)."""
    h = 1.0 + PLANE_MARGIN - 0.5 * gather.cell
    q = p
    for _ in range(2):
        q = np.clip(q, -h, h)
        q = q - dot(q - point, normal)[:, None] * normal
    return q


def extension_light(world, s, hits, rows: np.ndarray, d: np.ndarray, color: np.ndarray):
    """What the extensions add to the local term of hits `rows` (k, 3): the material's emission,
    with caustics kd·C·E of the photon map (tracer/caustics.py), and with radiosity kd·C·H at
    the hit (the ambient term is already zero: tracer/world.py)."""
    mats = world.materials
    out = mats.emission[s.mat] if world.emissive else np.zeros((len(rows), 3))
    if world.caustics_lookup is not None:  # caustics: tracer/caustics.py
        out = out + caustic_light(world, s, rows, d, color)
    g = world.gather
    if g is None:
        return out
    kd = mats.kd[s.mat]
    lit = np.flatnonzero(kd > 0.0)
    if not len(lit):
        return out
    p, ng = s.p[lit], s.ng[lit]
    side = (dot(ng, d[lit]) > 0.0).astype(np.int64)  # the ray arrives at the back side
    h = g.irradiance(p, ng, side)
    kind = hits.kind[rows[lit]]
    miss = np.flatnonzero((kind == PLANE) & ~(np.abs(h).sum(axis=1) > 0.0))
    if len(miss):  # on a plane beyond its patches: the nearest point of the region
        pi = hits.idx[rows[lit[miss]]]
        q = plane_fallback(g, p[miss], world.prims.plane_point[pi], world.prims.plane_normal[pi])
        h[miss] = g.irradiance(q, ng[miss], side[miss])
    out[lit] += (kd[lit][:, None] * color[lit]) * h
    return out
