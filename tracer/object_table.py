"""A scene's objects as arrays (scene-v1 ``objects``), validated in batches.

:class:`ObjectTable` holds spheres, cones and polygons as arrays (centres, radii, a CSR table of
polygon vertices) and the rarer kinds (planes, triangles, meshes) as their pydantic models, with
each object's kind, row and material in document order. It is a read-only sequence:
``table[i]`` builds object i's model (tracer/scene_objects.py), so code that reads
``scene.objects[i].radius`` works as before, without a model per object at load.

:func:`validate_objects` checks a document's ``objects`` list (or the columns the NFF reader
makes, :class:`ObjectColumns`) kind by kind with numpy. Every object the batch checks cannot
vouch for (a wrong key, a string for a number, a radius of 0, ...) is validated by its pydantic
model instead, so that the errors, and their field paths, are exactly pydantic's.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from itertools import chain, repeat
from operator import itemgetter
from typing import Any

import numpy as np
from pydantic import BaseModel, TypeAdapter, ValidationError

from .scene_errors import convert_errors, semantic
from .scene_objects import OBJECT_TYPES, Cone, Object, Polygon, Sphere

__all__ = [
    "KINDS",
    "ObjectColumns",
    "ObjectTable",
    "polygon_issues",
    "raw_polygon_issues",
    "table_polygon_issues",
    "validate_objects",
]

KINDS = ("sphere", "plane", "cone", "polygon", "triangles", "mesh")
SPHERE, PLANE, CONE, POLYGON = 0, 1, 2, 3
_KIND_OF = {k: i for i, k in enumerate(KINDS)}
_ARRAY_KINDS = (SPHERE, CONE, POLYGON)
_NUMBER_TYPES = {float, int}
_VEC_TYPES = {list, tuple}
_SPHERE_KEYS = frozenset(("type", "center", "radius", "material"))
_CONE_KEYS = frozenset(("type", "base", "base_radius", "apex", "apex_radius", "material"))
_POLYGON_KEYS = frozenset(("type", "vertices", "material"))
_OBJECT = TypeAdapter(Object)


class _ObjectList(BaseModel):
    """Only for error messages: where convert_errors looks up a field's model."""

    objects: list[Object]


# -- columns in, one table out ---------------------------------------------------------------------
@dataclass
class ObjectColumns:
    """Objects as columns, not yet checked: what the NFF reader and the document's batch
    extraction make. Spheres, cones and polygons are arrays (rows in document order); ``other``
    holds every remaining object as (document index, the object as given)."""

    count: int
    kind: np.ndarray  # (n,) int8; -1 for the objects in `other`
    material: np.ndarray  # (n,) index into names (-1 for `other`)
    names: list[str]
    sph_center: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    sph_radius: np.ndarray = field(default_factory=lambda: np.zeros(0))
    cone_base: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    cone_base_radius: np.ndarray = field(default_factory=lambda: np.zeros(0))
    cone_apex: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    cone_apex_radius: np.ndarray = field(default_factory=lambda: np.zeros(0))
    poly_start: np.ndarray = field(default_factory=lambda: np.zeros(1, np.int64))
    poly_vertices: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    other: list[tuple[int, Any]] = field(default_factory=list)

    def rows(self, kind: int) -> np.ndarray:
        """Document indices of the rows of one array kind, in row order."""
        return np.flatnonzero(self.kind == kind)

    def as_dict(self, index: int, row: int, kind: int) -> dict:
        """Row `row` of an array kind as the document's dict (for pydantic's messages)."""
        name = self.names[self.material[index]]
        if kind == SPHERE:
            return {"type": "sphere", "center": self.sph_center[row].tolist(),
                    "radius": float(self.sph_radius[row]), "material": name}  # fmt: skip
        if kind == CONE:
            return {"type": "cone", "base": self.cone_base[row].tolist(),
                    "base_radius": float(self.cone_base_radius[row]),
                    "apex": self.cone_apex[row].tolist(),
                    "apex_radius": float(self.cone_apex_radius[row]), "material": name}  # fmt: skip
        a, b = self.poly_start[row], self.poly_start[row + 1]
        return {"type": "polygon", "vertices": self.poly_vertices[a:b].tolist(), "material": name}

    def to_dicts(self) -> list:
        """The objects as the document's list of dicts (NFF's parse_nff returns this)."""
        out: list = [None] * self.count
        for kind in (SPHERE, CONE, POLYGON):
            for row, index in enumerate(self.rows(kind).tolist()):
                out[index] = self.as_dict(index, row, kind)
        for index, obj in self.other:
            out[index] = obj
        return out


def _numbers_ok(values: list) -> bool:
    return set(map(type, values)) <= _NUMBER_TYPES


def _vecs_ok(values: list) -> bool:
    return (set(map(type, values)) <= _VEC_TYPES and set(map(len, values)) <= {3}
            and _numbers_ok(list(chain.from_iterable(values))))  # fmt: skip


def _polygon_ok(v: Any) -> bool:
    """One polygon's vertices fit the batch rules (3+ finite triples of numbers)."""
    if type(v) is not list or len(v) < 3 or not _vecs_ok(v):
        return False
    try:
        return bool(np.isfinite(np.array(v, np.float64)).all())
    except (OverflowError, ValueError, TypeError):
        return False


def _extract(objs: list, idx: list[int], fields: Sequence[str], vec: Sequence[bool]) -> tuple:
    """The fields of objs[idx] as float arrays, and the positions (into idx) that did not fit."""
    picked = [objs[i] for i in idx] if len(idx) != len(objs) else objs
    cols = [list(map(itemgetter(f), picked)) for f in fields]
    bad = np.zeros(len(idx), bool)
    out = []
    for col, is_vec in zip(cols, vec, strict=True):
        ok = _vecs_ok(col) if is_vec else _numbers_ok(col)
        if not ok:  # rare: find the rows one by one (they go to pydantic)
            each = [_vecs_ok([v]) if is_vec else _numbers_ok([v]) for v in col]
            bad |= ~np.array(each, bool)
            blank = [0.0] * 3 if is_vec else 0.0
            col = [v if good else blank for v, good in zip(col, each, strict=True)]
        try:
            arr = np.array(col, dtype=np.float64).reshape(len(idx), *((3,) if is_vec else ()))
        except (OverflowError, ValueError, TypeError):  # an integer too large for a float
            arr = np.zeros((len(idx), *((3,) if is_vec else ())))
            for j, v in enumerate(col):
                try:
                    arr[j] = v
                except (OverflowError, ValueError, TypeError):
                    bad[j] = True
        out.append(arr)
    return out, bad


def columns_from_list(objs: list) -> ObjectColumns:
    """A document's objects list → columns (C-level map over the dicts, no model per object);
    anything that does not fit the batch rules goes to ``other`` as given."""
    n = len(objs)
    kind = np.full(n, -1, np.int8)
    is_dict = np.fromiter(map(isinstance, objs, repeat(dict)), bool, n)
    dicts = [objs[i] for i in np.flatnonzero(is_dict).tolist()] if not is_dict.all() else objs
    didx = np.flatnonzero(is_dict)
    keysets = np.array(list(map(frozenset, dicts)) or [frozenset()], dtype=object)[: len(dicts)]
    tags = list(map(dict.get, dicts, repeat("type")))
    tag_arr = np.array([t if isinstance(t, str) else "" for t in tags] if not
                       set(map(type, tags)) <= {str} else tags, dtype=object)  # fmt: skip
    material = np.full(n, -1, np.int64)
    names: list[str] = []
    res = ObjectColumns(n, kind, material, names)
    specs = (
        (SPHERE, "sphere", _SPHERE_KEYS, ("center", "radius"), (True, False)),
        (CONE, "cone", _CONE_KEYS, ("base", "base_radius", "apex", "apex_radius"),
         (True, False, True, False)),
    )  # fmt: skip
    mats_all: dict[int, np.ndarray] = {}
    for k, tag, keys, fields, vec in specs:
        sel = np.flatnonzero((tag_arr == tag) & (keysets == keys)) if len(dicts) else []
        if not len(sel):
            continue
        rows = didx[sel].tolist()
        arrays, bad = _extract(objs, rows, fields, vec)
        mats = [objs[i]["material"] for i in rows]
        bad |= ~np.fromiter(map(isinstance, mats, repeat(str)), bool, len(rows))
        for a in arrays:
            bad |= ~np.isfinite(a.reshape(len(rows), -1)).all(axis=1)
        good = ~bad
        gi = np.asarray(rows)[good]
        kind[gi] = k
        mats_all[k] = np.array(mats, dtype=object)[good]
        arrays = [a[good] for a in arrays]
        if k == SPHERE:
            res.sph_center, res.sph_radius = arrays
        else:
            res.cone_base, res.cone_base_radius, res.cone_apex, res.cone_apex_radius = arrays
    sel = np.flatnonzero((tag_arr == "polygon") & (keysets == _POLYGON_KEYS)) if len(dicts) else []
    if len(sel):
        rows = didx[sel].tolist()
        picked = [objs[i] for i in rows]
        verts = list(map(itemgetter("vertices"), picked))
        mats = list(map(itemgetter("material"), picked))
        ok = set(map(type, verts)) <= {list} and _vecs_ok(list(chain.from_iterable(verts)))
        lens = np.fromiter(map(len, verts), np.int64, len(rows)) if ok else None
        if ok:
            flat = np.array(list(chain.from_iterable(verts)), dtype=np.float64).reshape(-1, 3)
            start = np.concatenate([[0], np.cumsum(lens)])
            bad = lens < 3
            fin = np.isfinite(flat).all(axis=1)
            if not fin.all():
                bad |= np.add.reduceat(~fin, np.minimum(start[:-1], len(flat) - 1)) * (lens > 0) > 0
        else:  # rare: one by one
            bad = np.array([not _polygon_ok(v) for v in verts], bool)
            good_v = [v for v, b in zip(verts, bad, strict=True) if not b]
            flat = np.array([p for v in good_v for p in v], float).reshape(-1, 3)
            lens = np.array([len(v) for v in good_v], np.int64)
            start = np.concatenate([[0], np.cumsum(lens)])
            lens_all = np.zeros(len(rows), np.int64)
            lens_all[~bad] = lens
            lens = lens_all
        bad |= ~np.fromiter(map(isinstance, mats, repeat(str)), bool, len(rows))
        good = ~bad
        if ok and bad.any():  # drop the bad polygons' vertices
            keep = np.repeat(good, lens)
            flat = flat[keep]
            lens = lens[good]
        elif not ok:
            lens = lens[good]
        gi = np.asarray(rows)[good]
        kind[gi] = POLYGON
        mats_all[POLYGON] = np.array(mats, dtype=object)[good]
        res.poly_vertices = flat
        res.poly_start = np.concatenate([[0], np.cumsum(lens)]).astype(np.int64)
    # material names: one lookup per distinct name
    if mats_all:
        allm = np.concatenate([mats_all[k] for k in sorted(mats_all)])
        uniq, inv = np.unique(allm.astype(str), return_inverse=True)
        names.extend(uniq.tolist())
        pos = 0
        for k in sorted(mats_all):
            sel = np.flatnonzero(kind == k)
            material[sel] = inv[pos : pos + len(sel)]
            pos += len(sel)
    res.other = [(i, objs[i]) for i in np.flatnonzero(kind < 0).tolist()]
    return res


# -- the table -------------------------------------------------------------------------------------
class ObjectTable(Sequence):
    """A scene's validated objects (see the module's docstring). Immutable."""

    def __init__(self, cols: ObjectColumns, models: dict[int, BaseModel]) -> None:
        cols = _merge_models(cols, models)  # spheres, cones, polygons pydantic validated: rows
        self.array_kind = cols.kind.astype(np.int8)  # -1: the object is in `models`
        self.kind = self.array_kind.copy()
        self.models = {i: m for i, m in models.items() if _KIND_OF[m.type] not in _ARRAY_KINDS}
        for index, model in self.models.items():
            self.kind[index] = _KIND_OF[model.type]
        self.row = np.zeros(cols.count, np.int64)
        for k in _ARRAY_KINDS:
            sel = self.array_kind == k
            self.row[sel] = np.arange(int(sel.sum()))
        self.names = list(cols.names)
        self.material = cols.material.astype(np.int64)
        self.sph_center, self.sph_radius = cols.sph_center, cols.sph_radius
        self.cone_base, self.cone_apex = cols.cone_base, cols.cone_apex
        self.cone_base_radius, self.cone_apex_radius = cols.cone_base_radius, cols.cone_apex_radius
        self.poly_start, self.poly_vertices = cols.poly_start, cols.poly_vertices
        for a in (self.kind, self.array_kind, self.row, self.material, self.sph_center,
                  self.sph_radius, self.cone_base, self.cone_apex, self.cone_base_radius,
                  self.cone_apex_radius, self.poly_start, self.poly_vertices):  # fmt: skip
            a.flags.writeable = False

    def __len__(self) -> int:
        return len(self.kind)

    def material_name(self, index: int) -> str:
        model = self.models.get(index)
        return model.material if model is not None else self.names[self.material[index]]

    def used_material_names(self) -> set[str]:
        """The set of material names the objects use (set(material_names()), without a list
        of one name per object)."""
        used = np.unique(self.material[self.material >= 0]).tolist()
        return {self.names[i] for i in used} | {m.material for m in self.models.values()}

    def material_names(self) -> list[str]:
        """Every object's material name, in document order."""
        arr = np.array(self.names + [""], dtype=object)[
            np.where(self.material >= 0, self.material, len(self.names))
        ]
        for index, model in self.models.items():
            arr[index] = model.material
        return arr.tolist()

    def __getitem__(self, index):  # type: ignore[override]
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(len(self)))]
        index = range(len(self))[index]
        model = self.models.get(index)
        if model is not None:
            return model
        k, r, name = int(self.array_kind[index]), int(self.row[index]), self.material_name(index)
        if k == SPHERE:
            return Sphere.model_construct(
                type="sphere",
                center=tuple(self.sph_center[r].tolist()),
                radius=float(self.sph_radius[r]),
                material=name,
            )
        if k == CONE:
            return Cone.model_construct(
                type="cone", base=tuple(self.cone_base[r].tolist()),
                base_radius=float(self.cone_base_radius[r]), apex=tuple(self.cone_apex[r].tolist()),
                apex_radius=float(self.cone_apex_radius[r]), material=name,
            )  # fmt: skip
        a, b = self.poly_start[r], self.poly_start[r + 1]
        verts = list(map(tuple, self.poly_vertices[a:b].tolist()))
        return Polygon.model_construct(type="polygon", vertices=verts, material=name)

    def polygon(self, row: int) -> np.ndarray:
        return self.poly_vertices[self.poly_start[row] : self.poly_start[row + 1]]

    def dump(self, mode: str = "python", exclude_none: bool = False) -> list[dict]:
        """The objects as model_dump would write them (field order; tuples in python mode)."""
        vec = list if mode == "json" else tuple
        out: list = [None] * len(self)
        names = self.names
        mats = self.material.tolist()
        idx = np.flatnonzero(self.array_kind == SPHERE).tolist()
        for i, c, r in zip(idx, self.sph_center.tolist(), self.sph_radius.tolist(), strict=True):
            out[i] = {"type": "sphere", "center": vec(c), "radius": r, "material": names[mats[i]]}
        idx = np.flatnonzero(self.array_kind == CONE).tolist()
        cone_rows = (self.cone_base.tolist(), self.cone_base_radius.tolist(),
                     self.cone_apex.tolist(), self.cone_apex_radius.tolist())  # fmt: skip
        for i, b, br, a, ar in zip(idx, *cone_rows, strict=True):
            out[i] = {"type": "cone", "base": vec(b), "base_radius": br, "apex": vec(a),
                      "apex_radius": ar, "material": names[mats[i]]}  # fmt: skip
        idx = np.flatnonzero(self.array_kind == POLYGON).tolist()
        flat = self.poly_vertices.tolist() if mode == "json" else list(
            map(tuple, self.poly_vertices.tolist()))  # fmt: skip
        st = self.poly_start.tolist()
        for r, i in enumerate(idx):
            out[i] = {"type": "polygon", "vertices": flat[st[r] : st[r + 1]],
                      "material": names[mats[i]]}  # fmt: skip
        for i, model in self.models.items():
            out[i] = model.model_dump(mode=mode, exclude_none=exclude_none)
        return out

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ObjectTable):
            return NotImplemented
        return len(self) == len(other) and self.dump() == other.dump()

    def __hash__(self) -> int:
        return hash((len(self), self.kind.tobytes()))

    def __repr__(self) -> str:
        kinds, counts = np.unique(self.kind, return_counts=True)
        counts = {KINDS[k]: int(c) for k, c in zip(kinds, counts, strict=True)}
        return f"ObjectTable({len(self)} objects: {counts})"


# -- validation ------------------------------------------------------------------------------------
def _object_errors(index: int, exc: ValidationError) -> list[tuple[str, str]]:
    """pydantic's errors for objects[index], as (location below 'objects', message)."""
    entries = convert_errors(exc, _ObjectList, OBJECT_TYPES, prefix=("objects", index))
    return [(e["loc"].split(".", 1)[1] if "." in e["loc"] else "", e["msg"]) for e in entries]


def _zero_rows(v: np.ndarray) -> np.ndarray:
    """scene_fields._zero_length for each row: x*x + y*y + z*z == 0, in that order."""
    return v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1] + v[:, 2] * v[:, 2] == 0.0


def validate_objects(value: Any) -> ObjectTable:
    """A document's ``objects`` (a list, or ObjectColumns) → an ObjectTable; raises the
    scene's semantic error, located below ``objects``, with pydantic's own messages."""
    if isinstance(value, ObjectTable):
        return value
    if isinstance(value, ObjectColumns):
        cols = value
    elif isinstance(value, list):
        cols = columns_from_list(value)
    else:
        try:
            TypeAdapter(list[Object]).validate_python(value)
        except ValidationError as exc:
            entries = convert_errors(exc, _ObjectList, OBJECT_TYPES, prefix=("objects",))
            raise semantic([(e["loc"].split(".", 1)[1] if "." in e["loc"] else "", e["msg"])
                            for e in entries]) from None  # fmt: skip
        raise AssertionError("unreachable: a non-list objects value validated")
    # the rules the batch extraction does not check: they send a row to pydantic
    moved: list[tuple[int, dict]] = []
    keep = {}
    checks = (
        (SPHERE, lambda: ~(cols.sph_radius > 0)),
        (CONE, lambda: ((cols.cone_base_radius < 0) | (cols.cone_apex_radius < 0)
                        | ((cols.cone_base_radius == 0) & (cols.cone_apex_radius == 0))
                        | _zero_rows(cols.cone_apex - cols.cone_base))),
        (POLYGON, lambda: np.diff(cols.poly_start) < 3),
    )  # fmt: skip
    for k, bad_of in checks:
        rows = cols.rows(k)
        bad = bad_of() if len(rows) else np.zeros(0, bool)
        keep[k] = ~bad
        for r in np.flatnonzero(bad).tolist():
            moved.append((int(rows[r]), cols.as_dict(int(rows[r]), r, k)))
    if moved:
        cols = _without(cols, keep)
    models: dict[int, BaseModel] = {}
    issues: list[tuple[str, str]] = []
    for index, obj in sorted(cols.other + moved, key=itemgetter(0)):
        try:
            models[index] = _OBJECT.validate_python(obj)
        except ValidationError as exc:
            issues += _object_errors(index, exc)
    if issues:
        raise semantic(issues)
    # objects pydantic validated that are spheres, cones or polygons stay models: a table row
    # per kind is only an optimisation for the bulk
    return ObjectTable(cols, models)


def _without(cols: ObjectColumns, keep: dict[int, np.ndarray]) -> ObjectColumns:
    """cols without the rows keep marks False (their objects move to pydantic)."""
    kind = cols.kind.copy()
    material = cols.material.copy()
    for k, ok in keep.items():
        rows = cols.rows(k)
        kind[rows[~ok]] = -1
        material[rows[~ok]] = -1
    pk = keep[POLYGON]
    lens = np.diff(cols.poly_start)
    return ObjectColumns(
        cols.count, kind, material, cols.names,
        cols.sph_center[keep[SPHERE]], cols.sph_radius[keep[SPHERE]],
        cols.cone_base[keep[CONE]], cols.cone_base_radius[keep[CONE]],
        cols.cone_apex[keep[CONE]], cols.cone_apex_radius[keep[CONE]],
        np.concatenate([[0], np.cumsum(lens[pk])]).astype(np.int64),
        cols.poly_vertices[np.repeat(pk, lens)], list(cols.other),
    )  # fmt: skip


def _merge_models(cols: ObjectColumns, models: dict[int, BaseModel]) -> ObjectColumns:
    """cols with the spheres, cones and polygons among `models` added as rows, in document
    order (rare: objects pydantic had to validate, e.g. numbers given as numpy scalars)."""
    extra = {i: m for i, m in models.items() if _KIND_OF[m.type] in _ARRAY_KINDS}
    if not extra:
        return cols
    kind, material, names = cols.kind.copy(), cols.material.copy(), list(cols.names)
    where = {name: j for j, name in enumerate(names)}
    for i, m in extra.items():
        kind[i] = _KIND_OF[m.type]
        material[i] = where.setdefault(m.material, len(where))
        if len(where) > len(names):
            names.append(m.material)

    def merged(k: int, arrays: list[np.ndarray], new: list[list]) -> list[np.ndarray]:
        old_rows = cols.rows(k)
        add = sorted(i for i, m in extra.items() if _KIND_OF[m.type] == k)
        order = np.argsort(np.concatenate([old_rows, add]), kind="stable")
        return [np.concatenate([a, np.asarray(v, np.float64).reshape(len(add), *a.shape[1:])])
                [order] for a, v in zip(arrays, new, strict=True)]  # fmt: skip

    def values(k: int, attrs: tuple[str, ...]) -> list[list]:
        ms = [extra[i] for i in sorted(extra) if _KIND_OF[extra[i].type] == k]
        return [[getattr(m, a) for m in ms] for a in attrs]

    out = ObjectColumns(cols.count, kind, material, names, other=list(cols.other))
    out.sph_center, out.sph_radius = merged(
        SPHERE, [cols.sph_center, cols.sph_radius], values(SPHERE, ("center", "radius"))
    )
    (out.cone_base, out.cone_base_radius, out.cone_apex, out.cone_apex_radius) = merged(
        CONE, [cols.cone_base, cols.cone_base_radius, cols.cone_apex, cols.cone_apex_radius],
        values(CONE, ("base", "base_radius", "apex", "apex_radius")))  # fmt: skip
    polys = {int(i): cols.poly_vertices[cols.poly_start[r]:cols.poly_start[r + 1]]
             for r, i in enumerate(cols.rows(POLYGON))}  # fmt: skip
    polys.update({i: np.asarray(m.vertices, np.float64) for i, m in extra.items()
                  if m.type == "polygon"})  # fmt: skip
    pieces = [polys[i] for i in sorted(polys)]
    out.poly_vertices = np.concatenate(pieces).reshape(-1, 3) if pieces else np.zeros((0, 3))
    out.poly_start = np.concatenate([[0], np.cumsum([len(p) for p in pieces])]).astype(np.int64)
    return out


# -- polygons: degenerate or not planar ------------------------------------------------------------
def raw_polygon_issues(data: Mapping) -> list[tuple[str, str]]:
    """polygon_issues of a document that failed validation, for its well-formed polygons."""
    objs = data.get("objects")
    if isinstance(objs, ObjectColumns):
        objs = objs.to_dicts()
    if not isinstance(objs, list):
        return []
    good = []
    for i, o in enumerate(objs):
        verts = o.get("vertices") if isinstance(o, Mapping) and o.get("type") == "polygon" else None
        try:
            arr = np.asarray(verts, dtype=np.float64)
        except (TypeError, ValueError):
            continue
        if arr.ndim == 2 and arr.shape[0] >= 3 and arr.shape[1] == 3 and np.isfinite(arr).all():
            good.append((i, arr.tolist()))
    return polygon_issues(good)


def polygon_issues(polys: list[tuple[int, list]]) -> list[tuple[str, str]]:
    """(loc, message) for degenerate or non-planar polygons, checked in batches of equal vertex
    count: (object index, vertices) pairs in; a scene may hold thousands (SPD's gears)."""
    groups: dict[int, list[tuple[int, list]]] = {}
    for item in polys:
        groups.setdefault(len(item[1]), []).append(item)
    issues: list[tuple[str, str]] = []
    for group in groups.values():
        pts = np.asarray([v for _, v in group], dtype=np.float64)  # (k, m, 3)
        issues += _group_issues([i for i, _ in group], pts)
    return issues


def table_polygon_issues(table: ObjectTable) -> list[tuple[str, str]]:
    """polygon_issues of a table's polygons (the same batches, in the same order)."""
    counts = np.diff(table.poly_start)
    if not len(counts):
        return []
    index = np.flatnonzero(table.array_kind == POLYGON)
    sizes, first = np.unique(counts, return_index=True)
    issues: list[tuple[str, str]] = []
    for m in sizes[np.argsort(first)].tolist():  # groups in order of first appearance
        if len(sizes) == 1:  # all polygons have m vertices: the CSR table is (k, m, 3) already
            rows, pts = np.arange(len(counts)), table.poly_vertices.reshape(len(counts), m, 3)
        else:
            rows = np.flatnonzero(counts == m)
            pts = table.poly_vertices[table.poly_start[rows][:, None] + np.arange(m)]
        issues += _group_issues(index[rows].tolist(), pts)
    return issues


def _triangle_measures(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """extent, size and area of _group_issues for triangles (k, 3, 3), the same values bit for
    bit, with vertex-wise operations on (k, 3) arrays instead of reductions over the small
    axes: numpy reduces a middle axis in order ((a + b) + c), max and min are exact, np.cross
    is the elementwise a1*b2 - a2*b1 formula either way."""
    p0, p1, p2 = pts[:, 0], pts[:, 1], pts[:, 2]
    centre = (p0 + p1 + p2) / 3.0  # pts.mean(axis=1)
    q0, q1, q2 = p0 - centre, p1 - centre, p2 - centre
    a = np.maximum(np.maximum(np.abs(q0), np.abs(q1)), np.abs(q2))
    extent = np.maximum(np.maximum(a[:, 0], a[:, 1]), a[:, 2])
    safe = np.where(extent > 0.0, extent, 1.0)[:, None]
    q0, q1, q2 = q0 / safe, q1 / safe, q2 / safe
    box = np.maximum(np.maximum(q0, q1), q2) - np.minimum(np.minimum(q0, q1), q2)
    size = np.linalg.norm(box, axis=1)
    normal = np.cross(q0, q1) + np.cross(q1, q2) + np.cross(q2, q0)
    return extent, size, 0.5 * np.linalg.norm(normal, axis=1)


def _group_issues(idx: list[int], pts: np.ndarray) -> list[tuple[str, str]]:
    """The issues of k polygons of m vertices each, pts (k, m, 3), objects idx (only the
    polygons with an issue are visited one by one)."""
    if pts.shape[1] == 3:  # a triangle lies in its plane: SVD's third singular value is 0 up
        extent, size, area = _triangle_measures(pts)  # to rounding (~1e-16 of the size, vs
        dist = np.zeros(pts.shape[:2])  # the 1e-6 allowed)
    else:
        pts = pts - pts.mean(axis=1, keepdims=True)  # centred: small polygons far away keep area
        extent = np.abs(pts).max(axis=(1, 2))
        safe = np.where(extent > 0.0, extent, 1.0)
        pts = pts / safe[:, None, None]  # unit scale: no overflow or underflow whatever the units
        size = np.linalg.norm(pts.max(axis=1) - pts.min(axis=1), axis=1)  # box diagonal
        nxt = np.roll(pts, -1, axis=1)
        area = 0.5 * np.linalg.norm(np.cross(pts, nxt).sum(axis=1), axis=1)
        normal = np.linalg.svd(pts)[2][:, 2]  # least-squares plane through the centroid
        dist = np.abs(np.einsum("kmj,kj->km", pts, normal))
    worst = dist.argmax(axis=1)
    far = dist[np.arange(len(dist)), worst]
    coincide = (extent == 0.0) | (size == 0.0)
    flat = ~coincide & (area <= 1e-12 * size * size)
    bent = ~coincide & ~flat & (far > 1e-6 * size)
    issues: list[tuple[str, str]] = []
    for k in np.flatnonzero(coincide | flat | bent).tolist():
        loc = f"objects.{idx[k]}.vertices"
        if coincide[k]:
            issues.append((loc, "polygon is degenerate: all vertices coincide"))
        elif flat[k]:
            issues.append((loc, "polygon is degenerate: zero area (collinear vertices?)"))
        else:
            issues.append((loc, f"polygon vertices are not coplanar: vertex {worst[k]} is "
                           f"{far[k] * extent[k]:.3g} from the best-fit plane "
                           f"(tolerance {1e-6 * size[k] * extent[k]:.3g})"))  # fmt: skip
    return issues
