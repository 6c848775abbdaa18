"""The NFF reader's objects as columns (tracer.object_table.ObjectColumns), gathered run by run.

An NFF file lists its geometry entity by entity, but mostly as long runs of one kind (SPD's tetra:
65,536 ``p 3`` in a row): :func:`run_length` finds such a run with list slices (no Python step per
entity), and :class:`Columns` keeps each run's numbers as one array.
"""

from __future__ import annotations

import numpy as np

from ..object_table import CONE, POLYGON, SPHERE, ObjectColumns

__all__ = ["Columns", "run_length"]

_WIDTH = {SPHERE: 4, CONE: 8}


def run_length(toks: list[str], i: int, stride: int, head: str, count: str | None) -> int:
    """How many entities from toks[i] on have ``head`` at every ``stride``-th token (and
    ``count`` right after it, for ``p``), all complete: at least 1 (the one at i)."""
    n = len(toks)
    length, probe = 1, 16
    while i + (length + 1) * stride <= n:
        a = i + length * stride
        end = min(a + probe * stride, n - stride + 1)  # entities that start there are complete
        heads = toks[a:end:stride]
        counts = toks[a + 1 : end + 1 : stride] if count is not None else None
        same = counts is None or counts.count(count) == len(heads)
        if heads.count(head) == len(heads) and same:
            length += len(heads)
            probe *= 2
            continue
        for j, h in enumerate(heads):  # the first entity that differs
            if h != head or (counts is not None and counts[j] != count):
                return length + j
        raise AssertionError("unreachable")
    return length


class Columns:
    """Objects in document order: spheres, cones and polygons as arrays, the rest as dicts."""

    def __init__(self) -> None:
        self.kinds: list[np.ndarray] = []  # per chunk: kind of each object (-1: `other`)
        self.mats: list[np.ndarray] = []  # material number (m<k> -> k; -1 for `other`)
        self.heads: list[np.ndarray] = []  # token index of each object's entity
        self.values: dict[int, list[np.ndarray]] = {SPHERE: [], CONE: [], POLYGON: []}
        self.poly_counts: list[np.ndarray] = []
        self.other: list[tuple[int, dict]] = []
        self.count = 0
        self._at: np.ndarray | None = None

    def add(self, kind: int, material: int, heads: np.ndarray, values: np.ndarray) -> None:
        """Rows of one kind and material: values (k, width); for polygons width = 3 * vertices."""
        k = len(heads)
        self.kinds.append(np.full(k, kind, np.int8))
        self.mats.append(np.full(k, material, np.int64))
        self.heads.append(np.asarray(heads, np.int64))
        self.values[kind].append(values)
        if kind == POLYGON:
            self.poly_counts.append(np.full(k, values.shape[1] // 3, np.int64))
        self.count += k

    def add_other(self, obj: dict, head: int) -> None:
        self.other.append((self.count, obj))
        self.add_index(head)

    def add_index(self, head: int) -> None:
        self.kinds.append(np.full(1, -1, np.int8))
        self.mats.append(np.full(1, -1, np.int64))
        self.heads.append(np.full(1, head, np.int64))
        self.count += 1

    def at(self) -> np.ndarray:
        """The token index of every object's entity."""
        if self._at is None:
            self._at = np.concatenate(self.heads) if self.heads else np.zeros(0, np.int64)
        return self._at

    def columns(self, names: list[str]) -> ObjectColumns:
        def cat(chunks: list[np.ndarray], dtype: type) -> np.ndarray:
            return np.concatenate(chunks).astype(dtype) if chunks else np.zeros(0, dtype)

        out = ObjectColumns(self.count, cat(self.kinds, np.int8), cat(self.mats, np.int64), names)
        sph = self.values[SPHERE]
        if sph:
            a = np.concatenate(sph)
            out.sph_center, out.sph_radius = a[:, :3].copy(), a[:, 3].copy()
        cone = self.values[CONE]
        if cone:
            a = np.concatenate(cone)  # base xyz, base radius, apex xyz, apex radius
            out.cone_base, out.cone_base_radius = a[:, 0:3].copy(), a[:, 3].copy()
            out.cone_apex, out.cone_apex_radius = a[:, 4:7].copy(), a[:, 7].copy()
        poly = self.values[POLYGON]
        if poly:
            out.poly_vertices = np.concatenate([v.reshape(-1, 3) for v in poly])
            counts = np.concatenate(self.poly_counts)
            out.poly_start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        out.other = list(self.other)
        return out
