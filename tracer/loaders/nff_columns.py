"""The NFF reader's tokens and objects: the text's tokens (:class:`Tokens`), runs of one entity
found and read as arrays, the objects as columns (tracer.object_table.ObjectColumns).

An NFF file lists its geometry entity by entity, but mostly as long runs of one kind (SPD's tetra:
65,536 ``p 3`` in a row): :meth:`Tokens.run_length` finds such a run (no Python step per entity),
:meth:`Tokens.block` reads its numbers as one array, and :class:`Columns` keeps each run's
numbers. ASCII text is tokenized by the compiled scanner (tracer/native/scan.c: offsets and
float values in one pass); other text by ``str.split`` and ``float``, as before.
"""

from __future__ import annotations

import math

import numpy as np

from ..native.scan import DIGITS, NUMBER, scan
from ..object_table import CONE, POLYGON, SPHERE, ObjectColumns

__all__ = ["Columns", "Tokens", "run_length"]
_LETTER = {"s": 1, "p": 2, "c": 3, "pp": 4}  # the entities read in runs (scan.c's codes)


class Tokens:
    """The white-space separated tokens of a text, as ``text.split()`` gives them: ``len``,
    ``tokens[i]`` and ``tokens[a:b]`` are str.split()'s; ``value``/``flags`` (ASCII text only,
    else None) are the scanner's float values and flags (tracer/native/scan.py)."""

    def __init__(self, text: str) -> None:
        self.text = text
        try:
            data = text.encode("ascii")
        except UnicodeEncodeError:
            data = None
        if data is None:
            self.list: list[str] | None = text.split()
            self.value = self.flags = None
            self.n = len(self.list)
            return
        self.list = None
        self.start, self.end, self.value, self.flags = scan(data)
        self.n = len(self.start)
        self.code = self.flags >> 2  # scan.c: 1 's', 2 'p', 3 'c', 4 'pp', else 0
        self._gets, self._bounds = 0, None  # Python lists of the offsets, once often asked

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, k):
        if self.list is not None:
            return self.list[k]
        if isinstance(k, slice):
            a, b = self.start[k].tolist(), self.end[k].tolist()
            return [self.text[x:y] for x, y in zip(a, b, strict=True)]
        self._gets += 1
        if self._gets > 1000 and self._bounds is None:  # many entities read one by one (pp)
            self._bounds = (self.start.tolist(), self.end.tolist())
        if self._bounds is not None:
            return self.text[self._bounds[0][k] : self._bounds[1][k]]
        if k < 0:
            k += self.n
        return self.text[int(self.start[k]) : int(self.end[k])]

    def numbers(self, i: int, count: int) -> list[float] | None:
        """tokens[i : i + count] as floats if they are all plain, finite decimal numbers (the
        values float() gives), else None (the caller's float() decides and names the error)."""
        if self.value is None or i + count > self.n:
            return None
        vals = self.value[i : i + count].tolist()  # NaN where a token is not a number
        return vals if math.isfinite(sum(vals)) else None  # (a sum overflowing: float() decides)

    def run_length(self, i: int, stride: int, head: str, count: str | None) -> int:
        """:func:`run_length` of these tokens (the same answer), with arrays where scanned."""
        if self.list is not None:
            return run_length(self.list, i, stride, head, count)
        n, code = self.n, self.code
        want = _LETTER[head]
        if count is not None and not count.isdigit():  # '+3', '٣': one entity at a time
            return 1
        nv = float(count) if count is not None else None
        length, probe = 1, 16
        while i + (length + 1) * stride <= n:
            a = i + length * stride
            end = min(a + probe * stride, n - stride + 1)
            same = code[a:end:stride] == want
            if count is not None:  # the count token: the same digits as the first entity's
                c = slice(a + 1, end + 1, stride)
                same &= (self.flags[c] & DIGITS).astype(bool) & (self.value[c] == nv)
                same &= (self.end[c] - self.start[c]) == len(count)
            if same.all():
                length += len(same)
                probe *= 2
                continue
            return length + int(np.argmin(same))
        return length

    def block(self, i: int, count: int, stride: int, first: int) -> np.ndarray | None:
        """The numbers of `count` entities of `stride` tokens from i on, each from its token
        `first` on, as a (count, stride - first) array; None if one of them is not a plain,
        finite decimal number."""
        if self.list is not None:
            block = self.list[i : i + count * stride]
            try:
                cols = [list(map(float, block[o::stride])) for o in range(first, stride)]
                values = np.array(cols, dtype=np.float64).T
            except ValueError:
                return None
            return values if np.isfinite(values).all() else None
        if i + count * stride > self.n:  # cut short: the caller names the missing token
            return None
        sl = slice(i, i + count * stride)
        values = self.value[sl].reshape(count, stride)[:, first:]
        ok = (self.flags[sl].reshape(count, stride)[:, first:] & NUMBER).all()
        return values if ok and np.isfinite(values).all() else None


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
