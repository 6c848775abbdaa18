"""The caustic photon map as plain arrays, and its density estimate (tracer/caustics.py builds it).

A photon is where light from a point light lands on a diffuse surface after at least one specular
step: its point, the unit normal of the side it lands on, and its power (RGB), weighted so that
Σ power / (π r²) over the photons within r of a point is the caustic term's E there (the contract's
colour × Π k × cos θ × J; tracer/caustics.py's docstring). The estimate is a plain disc: every
photon within `radius` (3-d distance) of the point whose side's normal is within 60° of the
point's own side counts with weight 1, over the disc's area π r².

Photons are found through a hash grid of cell r: a point looks in the (at most 3 × 3 × 3) cells
its ball touches. Sums run per point over its pairs in a fixed order (cells in order, photons in
their sorted order), never split across calls: the image does not depend on the tiling.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, fields

import numpy as np

PAIR_BLOCK = 1 << 21  # (point, photon) pairs examined together
NORMAL_MIN = 0.5  # photons whose side's normal is within 60° of the point's
CORNERS = np.array([[i, j, m] for i in range(3) for j in range(3) for m in range(3)])


@dataclass
class PhotonMap:
    """The photons of one scene, in the World's normalised space. Plain arrays (to_bytes /
    from_bytes: numpy's .npz, no pickle)."""

    position: np.ndarray  # (P, 3) float32
    normal: np.ndarray  # (P, 3) float32 unit normal of the side each photon lands on
    power: np.ndarray  # (P, 3) float32 (module docstring)
    radius: np.ndarray  # () float64 the density estimate's radius, normalised units
    emitted: np.ndarray  # () int64 photons shot from the lights
    rays: np.ndarray  # () int64 photon rays traced (every generation)
    seconds: np.ndarray  # () float64 the build's time

    def __len__(self) -> int:
        return len(self.power)

    def to_bytes(self) -> bytes:
        buf = io.BytesIO()
        np.savez(buf, **{f.name: getattr(self, f.name) for f in fields(self)})
        return buf.getvalue()

    @classmethod
    def from_bytes(cls, data: bytes) -> PhotonMap:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            return cls(**{f.name: z[f.name] for f in fields(cls)})

    def as_dict(self) -> dict[str, np.ndarray]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def _keys(ijk: np.ndarray) -> np.ndarray:
    ijk = ijk + (1 << 20)
    return (ijk[..., 0] << 42) | (ijk[..., 1] << 21) | ijk[..., 2]


class Lookup:
    """E at any surface point from one photon map (module docstring)."""

    def __init__(self, pm: PhotonMap):
        self.map = pm
        self.r = float(pm.radius)
        self.cell = self.r
        keys = _keys(np.floor(pm.position / self.cell).astype(np.int64))
        order = np.argsort(keys, kind="stable")
        # component by component (1-d takes are the fastest gathers), in the grid's order
        self.xyz = [np.ascontiguousarray(pm.position[order, c], np.float64) for c in range(3)]
        self.nrm = [np.ascontiguousarray(pm.normal[order, c], np.float64) for c in range(3)]
        self.pow = [np.ascontiguousarray(pm.power[order, c], np.float64) for c in range(3)]
        self.ukeys, self.start, self.count = np.unique(keys[order], return_index=True,
                                                       return_counts=True)  # fmt: skip
        self.area = np.pi * self.r * self.r

    def irradiance(self, p: np.ndarray, n: np.ndarray) -> np.ndarray:
        """E (k, 3) at points p (k, 3) on the side of unit normal n (k, 3) (facing the viewer)."""
        k = len(p)
        out = np.zeros((k, 3))
        if not len(self.ukeys) or not k:
            return out
        lo = np.floor((p - self.r) / self.cell).astype(np.int64)
        hi = np.floor((p + self.r) / self.cell).astype(np.int64)
        ijk = lo[:, None, :] + CORNERS[None]  # (k, 27, 3)
        needed = (ijk <= hi[:, None, :]).all(axis=2)  # cells the ball can touch
        keys = _keys(ijk)
        pos = np.minimum(np.searchsorted(self.ukeys, keys), len(self.ukeys) - 1)
        cnt = np.where(needed & (self.ukeys[pos] == keys), self.count[pos], 0)  # (k, 8)
        per = cnt.sum(axis=1)
        ends = np.cumsum(per)
        a = 0
        while a < k:  # blocks of whole points, about PAIR_BLOCK pairs each
            base = ends[a - 1] if a else 0
            b = max(a + 1, int(np.searchsorted(ends, base + PAIR_BLOCK, side="right")))
            out[a:b] = self._block(p[a:b], n[a:b], cnt[a:b], pos[a:b])
            a = b
        return out

    def _block(self, p, n, cnt, pos):
        k = len(p)
        flat = cnt.ravel()
        total = int(flat.sum())
        if not total:
            return np.zeros((k, 3))
        first = np.cumsum(flat) - flat
        photon = np.repeat(self.start[pos.ravel()] - first, flat) + np.arange(total)
        query = np.repeat(np.repeat(np.arange(k), len(CORNERS)), flat)
        d2 = np.zeros(total)
        for c in range(3):
            dc = self.xyz[c].take(photon) - p[:, c].take(query)
            d2 += dc * dc
        inside = np.flatnonzero(d2 <= self.r * self.r)  # the ball first: about π/9 of the pairs
        photon, query = photon.take(inside), query.take(inside)
        agree = self.nrm[0].take(photon) * n[:, 0].take(query)
        agree += self.nrm[1].take(photon) * n[:, 1].take(query)
        agree += self.nrm[2].take(photon) * n[:, 2].take(query)
        keep = np.flatnonzero(agree > NORMAL_MIN)
        photon, query = photon.take(keep), query.take(keep)
        out = np.stack([np.bincount(query, self.pow[c].take(photon), minlength=k)
                        for c in range(3)], 1)  # fmt: skip
        return out / self.area
