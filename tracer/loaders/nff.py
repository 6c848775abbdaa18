"""NFF (Eric Haines' Neutral File Format, SPD's own format) → a scene-v1 document.

The rules are rayfarm's (docs/scene-format.md, "NFF files"):

- the file is a stream of white-space separated tokens; ``#`` starts a comment that runs to the
  end of the line; an entity's numbers may be spread over lines or share one;
- ``v`` + ``from x y z``, ``at x y z``, ``up x y z``, ``angle deg``, ``hither d`` (ignored),
  ``resolution nx ny``: the camera (fov_y_deg = angle) and the image size;
- ``b r g b``: background (anywhere, also before ``v``; black if absent);
- ``l x y z [r g b]``: a point light; without a colour each of the file's N lights gets 1/sqrt(N);
- ``f r g b Kd Ks Shine T ior``: the material of what follows: color, kd = Kd, ks = Ks
  (0 when Shine >= 100000), shininess = Shine, kr = Ks, kt = T, ior = ior if T > 0 else 1,
  ka = 0.1; the scene's ambient is white. Identical materials share one entry, named ``m0``,
  ``m1``, ... in order of first use; ``f`` lines no object uses are dropped;
- ``c`` base radius apex radius → ``cone``; ``s`` centre radius → ``sphere``; ``p n`` + n vertices
  → ``polygon`` (convex or not); ``pp n`` + n × (vertex, normal) → smooth triangles: a run of
  consecutive ``pp`` of one material becomes ONE ``triangles`` object with per-vertex ``normals``
  (identical vertex+normal pairs shared, polygons with n > 3 fanned from their first vertex).

Image defaults: spp 1, max_depth 5 (SPD's depth), seed 0.

Errors raise :class:`~tracer.scene.SceneError` located at ``line N`` with the offending token.
"""

from __future__ import annotations

import gc
import math
import re
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ..object_table import CONE, POLYGON, SPHERE
from ..scene import FORMAT, SceneError
from .nff_columns import Columns, Tokens

__all__ = ["ENTITIES", "NO_HIGHLIGHT", "looks_like_nff", "parse_nff", "parse_nff_located"]

ENTITIES = ("v", "b", "l", "f", "c", "s", "p", "pp")
NO_HIGHLIGHT = 100000.0  # Shine at or above this: no highlight (ks = 0)
NFF_KA = 0.1
VIEW_KEYS = ("from", "at", "up", "angle", "hither", "resolution")
_REQUIRED_VIEW = ("from", "at", "up", "angle", "resolution")
_ENTITY_LIST = ", ".join(ENTITIES)
_VIEW_OF = {
    "camera.eye": "from",
    "camera.look_at": "at",
    "camera.up": "up",
    "camera.fov_y_deg": "angle",
    "image.width": "resolution",
    "image.height": "resolution",
}
_COMMENT = re.compile(r"#[^\n]*")
_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
_FIELDS = {
    "b": ("red", "green", "blue"),
    "l": ("x", "y", "z"),
    "lc": ("red", "green", "blue"),
    "f": ("red", "green", "blue", "Kd", "Ks", "Shine", "T", "ior"),
    "c": (
        "base x",
        "base y",
        "base z",
        "base radius",
        "apex x",
        "apex y",
        "apex z",
        "apex radius",
    ),
    "s": ("centre x", "centre y", "centre z", "radius"),
    "from": ("x", "y", "z"),
    "at": ("x", "y", "z"),
    "up": ("x", "y", "z"),
    "angle": ("degrees",),
    "hither": ("distance",),
    "resolution": ("width", "height"),
}


def _strip_comments(text: str) -> str:
    """The text with every ``#`` comment blanked (line breaks kept, so line numbers hold)."""
    return _COMMENT.sub("", text) if "#" in text else text


def looks_like_nff(text: str) -> bool:
    """True if the text starts (after comments and white space) like an NFF file.

    That is ``v`` followed by ``from``, or one of the other entity letters followed by a number;
    a JSON or YAML scene never starts that way.
    """
    head = _strip_comments(text[:4096].lstrip("\ufeff")).split(None, 2)
    if len(head) < 3 and len(text) > 4096:  # a long comment block first, or a cut token
        head = _strip_comments(text.lstrip("\ufeff")).split(None, 2)
    if len(head) < 2:
        return False
    first, second = head[0], head[1]
    if first == "v":
        return second == "from"
    return first in ENTITIES and _NUMBER.fullmatch(second) is not None


class _Located:
    """Maps token indices to line numbers (computed on demand: only errors need it)."""

    def __init__(self, text: str) -> None:
        self._text = text
        self._ends: np.ndarray | None = None

    def line(self, token: int) -> int:
        if self._ends is None:
            counts = [len(ln.split()) for ln in self._text.split("\n")]
            self._ends = np.cumsum(counts)
        return int(np.searchsorted(self._ends, token, side="right")) + 1

    def last_line(self) -> int:
        return self._text.count("\n") + 1 - (1 if self._text.endswith("\n") else 0)


class _Parser:
    def __init__(self, text: str, name: str) -> None:
        self.name = name
        self.text = _strip_comments(text[1:] if text.startswith("\ufeff") else text)
        self.toks = Tokens(self.text)  # str.split()'s tokens (scanned: also their values)
        self.n = len(self.toks)
        self.where = _Located(self.text)
        self.background: list[float] | None = None
        self.background_at = -1
        self.view: dict[str, Any] | None = None
        self.view_at = -1
        self.view_tokens: dict[str, int] = {}  # from/at/up/... -> token index
        self.lights: list[tuple[list[float], list[float] | None, int]] = []
        self.materials: dict[tuple, str] = {}  # material key -> name (used ones only)
        self.material_docs: dict[str, dict] = {}
        self.material_at: dict[str, int] = {}  # name -> token index of its first f line
        self.current: tuple | None = None  # (key, doc) of the last f line
        self.current_at = -1
        self.run: dict[str, Any] | None = None  # open pp run
        self.cols = Columns()  # the objects, as columns (tracer/loaders/nff_columns.py)

    # -- errors --------------------------------------------------------------------------------
    def error(self, token: int, msg: str) -> SceneError:
        line = self.where.line(token) if token < self.n else self.where.last_line()
        return SceneError.at(f"line {line}", msg)

    def describe(self, token: int) -> str:
        return f"'{self.toks[token]}'" if token < self.n else "the end of the file"

    def number_error(self, k: int, what: str, head: int) -> SceneError:
        """The error for a token ``k`` that should be a number (``what``) of the entity at head."""
        ent = self.toks[head]
        if ent in ("p", "pp"):
            ent = f"{ent} {self.toks[head + 1]}"
        here = self.where.line(head) if head < self.n else 0
        there = self.where.line(k) if k < self.n else self.where.last_line()
        origin = f"'{ent}'" if here == there else f"'{ent}' at line {here}"
        got = self.describe(k)
        if k < self.n:
            tok = self.toks[k]
            try:
                value = float(tok)
            except ValueError:
                value = None
            if value is not None:  # a number after all: not finite
                return self.error(k, f"{what} of {origin} must be a finite number, got {got}")
            hint = ""
            if tok in ENTITIES or tok in VIEW_KEYS:
                hint = f": {origin} is cut short"
            return self.error(k, f"expected a number ({what} of {origin}), got {got}{hint}")
        return self.error(
            k, f"expected a number ({what} of {origin}), got {got}: {origin} is cut short"
        )

    # -- numbers -------------------------------------------------------------------------------
    def numbers(self, i: int, count: int, head: int, what: Callable[[int], str]) -> list[float]:
        """toks[i : i + count] as floats; otherwise an error naming the first bad token."""
        fast = self.toks.numbers(i, count)
        if fast is not None:
            return fast
        chunk = self.toks[i : i + count]
        try:
            vals = list(map(float, chunk))
        except ValueError:
            vals = None
        if vals is not None and len(vals) == count and math.isfinite(sum(vals)):
            return vals
        for j in range(count):
            k = i + j
            if k >= self.n:
                raise self.number_error(k, what(j), head)
            try:
                ok = math.isfinite(float(self.toks[k]))
            except ValueError:
                ok = False
            if not ok:
                raise self.number_error(k, what(j), head)
        return vals  # type: ignore[return-value]  # finite values whose sum overflowed

    def fields(self, i: int, key: str, head: int) -> list[float]:
        names = _FIELDS[key]
        return self.numbers(i, len(names), head, names.__getitem__)

    def count(self, i: int, head: int) -> int:
        """The vertex count after ``p``/``pp`` at toks[i]: an integer >= 3."""
        ent = self.toks[head]
        if i >= self.n:
            raise self.error(i, f"expected a vertex count after '{ent}', got the end of the file")
        tok = self.toks[i]
        try:
            n = int(tok)
        except ValueError:
            raise self.error(
                i, f"expected a vertex count (an integer) after '{ent}', got '{tok}'"
            ) from None
        if n < 3:
            raise self.error(i, f"a polygon needs at least 3 vertices, got '{ent} {tok}'")
        return n

    # -- entities ------------------------------------------------------------------------------
    def parse(self) -> dict:
        toks, n = self.toks, self.n
        i = 0
        prev = -1  # token index of the previous entity (for "too many numbers" hints)
        while i < n:
            t = toks[i]
            head = i
            if t == "s":
                prev = i + 5 * (self.rows(i, 5, "s", None, SPHERE) - 1)
                i = prev + 5
                continue
            elif t == "p":
                nv = self.count(i + 1, head)
                prev = i + (2 + 3 * nv) * (self.rows(i, 2 + 3 * nv, "p", toks[i + 1], POLYGON) - 1)
                i = prev + 2 + 3 * nv
                continue
            elif t == "pp":
                i = self.patch(i)
            elif t == "c":
                prev = i + 9 * (self.rows(i, 9, "c", None, CONE) - 1)
                i = prev + 9
                continue
            elif t == "f":
                i = self.material(i)
            elif t == "l":
                pos = self.fields(i + 1, "l", head)
                i += 4
                colour = None
                if i < n and _is_number(toks[i]):
                    colour = self.fields(i, "lc", head)
                    i += 3
                self.lights.append((pos, colour, head))
            elif t == "b":
                self.background = self.fields(i + 1, "b", head)
                self.background_at = head
                i += 4
            elif t == "v":
                i = self.viewpoint(i)
            elif _is_number(t):
                hint = ""
                if prev >= 0:
                    hint = (
                        f" (too many numbers for the '{toks[prev]}' at line "
                        f"{self.where.line(prev)}?)"
                    )
                raise self.error(i, f"unexpected number '{t}' where an entity was expected{hint}")
            else:
                extra = " (it belongs after 'v')" if t in VIEW_KEYS else ""
                raise self.error(
                    i, f"unknown entity '{t}' (NFF's entities are {_ENTITY_LIST}){extra}"
                )
            prev = head
        self.close_run()
        return self.document()

    def viewpoint(self, i: int) -> int:
        head = i
        if self.view is not None:
            raise self.error(
                i, f"a second 'v' (the first is at line {self.where.line(self.view_at)})"
            )
        view: dict[str, Any] = {}
        at: dict[str, int] = {}
        i += 1
        while i < self.n and self.toks[i] in VIEW_KEYS:
            key = self.toks[i]
            if key in view:
                raise self.error(i, f"'{key}' appears twice in the 'v' block")
            at[key] = i
            names = _FIELDS[key]
            view[key] = self.numbers(
                i + 1, len(names), i, lambda j, key=key, names=names: f"{key} {names[j]}"
            )
            i += 1 + len(names)
        missing = [k for k in _REQUIRED_VIEW if k not in view]
        if missing:
            got = self.describe(i)
            raise self.error(
                head,
                f"the 'v' block lacks {', '.join(repr(k) for k in missing)} "
                f"(it ends at {got}; expected {', '.join(VIEW_KEYS)})",
            )
        for j, value in enumerate(view["resolution"]):
            if value != int(value) or value < 1:
                raise self.error(
                    at["resolution"] + 1 + j,
                    f"resolution {('width', 'height')[j]} must be a positive integer, "
                    f"got {value:g}",
                )
        self.view, self.view_at, self.view_tokens = view, head, at
        return i

    def material(self, i: int) -> int:
        head = i
        r, g, b, kd, ks, shine, t, ior = self.fields(i + 1, "f", head)
        if t > 0 and ior <= 0:
            raise self.error(head, f"the index of refraction must be > 0 when T > 0, got {ior:g}")
        doc = {
            "color": [r, g, b],
            "ka": NFF_KA,
            "kd": kd,
            "ks": 0.0 if shine >= NO_HIGHLIGHT else ks,
            "shininess": shine,
            "kr": ks,
            "kt": t,
            "ior": ior if t > 0 else 1.0,
        }
        key = (r, g, b, doc["kd"], doc["ks"], shine, ks, t, doc["ior"])
        if self.current is None or self.current[0] != key:
            self.current = (key, doc)
            self.current_at = head
        return i + 9

    def material_name(self, head: int) -> str:
        if self.current is None:
            raise self.error(
                head, f"'{self.toks[head]}' comes before any 'f' line (an object needs a material)"
            )
        key, doc = self.current
        name = self.materials.get(key)
        if name is None:
            name = f"m{len(self.materials)}"
            self.materials[key] = name
            self.material_docs[name] = doc
            self.material_at[name] = self.current_at
        return name

    def rows(self, i: int, stride: int, head_tok: str, count_tok: str | None, kind: int) -> int:
        """The run of entities like the one at toks[i] (same letter, same vertex count, no
        other entity between), read in one batch; returns how many. A run whose numbers are not
        all finite is read entity by entity instead, which raises the error naming the token."""
        self.close_run()
        if self.current is None:  # as entity by entity: its numbers first, then the material
            self.entity_values(i, kind)
        name = self.material_name(i)
        count = self.toks.run_length(i, stride, head_tok, count_tok)
        values = self.toks.block(i, count, stride, 1 if count_tok is None else 2)
        if values is None:  # one by one: the error names the token (or the run is fine after all)
            values = np.array([self.entity_values(i + k * stride, kind) for k in range(count)])
        heads = np.arange(i, i + count * stride, stride)
        self.cols.add(kind, int(name[1:]), heads, values)
        return count

    def entity_values(self, head: int, kind: int) -> list[float]:
        """One sphere's, cone's or polygon's numbers (raising the error that names a bad one)."""
        if kind == SPHERE:
            return self.fields(head + 1, "s", head)
        if kind == CONE:
            return self.fields(head + 1, "c", head)
        nv = self.count(head + 1, head)

        def what(j: int) -> str:
            return f"{'xyz'[j % 3]} of vertex {j // 3 + 1}/{nv}"

        return self.numbers(head + 2, 3 * nv, head, what)

    def patch(self, i: int) -> int:
        head = i
        nv = self.count(i + 1, head)
        start = i + 2

        def what(j: int) -> str:
            part = ("vertex", "normal")[(j % 6) // 3]
            return f"{'xyz'[j % 3]} of {part} {j // 6 + 1}/{nv}"

        vals = self.numbers(start, 6 * nv, head, what)
        name = self.material_name(head)
        run = self.run
        if run is None or run["material"] != name:
            self.close_run()
            run = self.run = {"material": name, "values": [], "faces": [], "at": head, "nv": 0}
        base = run["nv"]
        run["values"].extend(vals)
        if nv == 3:
            run["faces"].append(base)
        else:
            run.setdefault("fans", []).append((base, nv, len(run["faces"])))
            run["faces"].append(-1)  # placeholder, expanded in close_run
        run["nv"] = base + nv
        return start + 6 * nv

    def close_run(self) -> None:
        run, self.run = self.run, None
        if run is None:
            return
        data = np.array(run["values"], dtype=np.float64).reshape(-1, 6)
        starts = np.asarray(run["faces"], dtype=np.int64)
        if "fans" in run:
            faces_parts = []
            fans = {pos: (base, nv) for base, nv, pos in run["fans"]}
            for pos, b in enumerate(starts):
                if b >= 0:
                    faces_parts.append(np.array([[b, b + 1, b + 2]]))
                else:
                    base, nv = fans[pos]
                    k = np.arange(1, nv - 1)
                    faces_parts.append(np.stack([np.full(nv - 2, base), base + k, base + k + 1], 1))
            faces = np.concatenate(faces_parts)
        else:
            faces = starts[:, None] + np.arange(3)
        # share identical (vertex, normal) pairs, keeping the order of first appearance
        _, first, inverse = np.unique(data, axis=0, return_index=True, return_inverse=True)
        order = np.argsort(first, kind="stable")
        rank = np.empty_like(order)
        rank[order] = np.arange(len(order))
        data = data[first[order]]
        faces = rank[inverse.reshape(-1)][faces]
        obj = {
            "type": "triangles",
            "vertices": data[:, :3].tolist(),
            "faces": faces.tolist(),
            "normals": data[:, 3:].tolist(),
            "material": run["material"],
        }
        self.cols.add_other(obj, run["at"])

    # -- the document --------------------------------------------------------------------------
    def document(self) -> dict:
        if self.view is None:
            if self.n == 0:
                raise SceneError.at(self.name, "empty NFF file (no 'v' viewpoint)")
            raise SceneError.at(self.name, "no 'v' viewpoint (from, at, up, angle, resolution)")
        v = self.view
        count = len(self.lights)
        default = [1.0 / math.sqrt(count)] * 3 if count else [1.0, 1.0, 1.0]
        lights = [
            {"type": "point", "position": pos, "color": list(col) if col else list(default)}
            for pos, col, _ in self.lights
        ]
        width, height = (int(x) for x in v["resolution"])
        return {
            "format": FORMAT,
            "camera": {
                "eye": v["from"],
                "look_at": v["at"],
                "up": v["up"],
                "fov_y_deg": v["angle"][0],
            },
            "image": {"width": width, "height": height, "spp": 1, "max_depth": 5, "seed": 0},
            "background": self.background if self.background is not None else [0.0, 0.0, 0.0],
            "ambient": [1.0, 1.0, 1.0],
            "lights": lights,
            "materials": self.material_docs,
            "objects": self.cols.columns(list(self.material_docs)),
        }

    def locator(self) -> Callable[[str], int | None]:
        """loc ('objects.3.vertices', 'materials.m1.kd', 'camera.up', ...) → its NFF line."""
        light_at = [at for *_, at in self.lights]
        view_at, bg = self.view_at, self.background_at

        def token_of(loc: str) -> int | None:
            parts = loc.split(".")
            head = parts[0]
            try:
                if head == "objects" and len(parts) > 1:
                    return int(self.cols.at()[int(parts[1])])
                if head == "lights" and len(parts) > 1:
                    return light_at[int(parts[1])]
                if head == "materials" and len(parts) > 1:
                    return self.material_at.get(parts[1])
            except (ValueError, IndexError):
                return None
            if head in ("camera", "image"):
                key = _VIEW_OF.get(".".join(parts[:2]))
                return self.view_tokens.get(key, view_at) if view_at >= 0 else None
            if head == "background":
                return bg if bg >= 0 else None
            return None

        def line_of(loc: str) -> int | None:
            token = token_of(loc)
            return None if token is None else self.where.line(token)

        return line_of


def _is_number(tok: str) -> bool:
    try:
        float(tok)
    except ValueError:
        return False
    return True


def _without_gc(fn: Callable[[], dict]) -> dict:
    """fn() with the cyclic garbage collector paused: building ~10^5 small lists otherwise
    triggers collections that walk the whole growing document (about a third of the time)."""
    if not gc.isenabled():
        return fn()
    gc.disable()
    try:
        return fn()
    finally:
        gc.enable()


def parse_nff_located(
    text: str, name: str = "<nff>"
) -> tuple[dict, Callable[[Sequence[dict]], list[dict]]]:
    """:func:`parse_nff` plus a function that adds NFF line numbers to validation errors.

    The second value maps a :class:`SceneError`'s ``.errors`` (locations in the document, e.g.
    ``objects.12.vertices``) to entries located at ``line N (objects.12.vertices)``.
    """
    parser = _Parser(text, name)
    doc = _without_gc(parser.parse)
    line_of = parser.locator()

    def relocate(errors: Sequence[dict]) -> list[dict]:
        out = []
        for e in errors:
            loc = str(e.get("loc", ""))
            line = line_of(loc) if loc else None
            out.append({"loc": f"line {line} ({loc})" if line else loc, "msg": e["msg"]})
        return out

    return doc, relocate


def parse_nff(text: str, name: str = "<nff>") -> dict:
    """An NFF file's text → a scene-v1 document (a plain dict for ``load_scene`` to validate).

    Raises :class:`SceneError` at ``line N`` for unknown entities, missing or non-finite numbers,
    bad vertex counts and cut-short entities; at ``name`` if there is no ``v`` viewpoint.
    """
    doc = _without_gc(_Parser(text, name).parse)
    doc["objects"] = _without_gc(doc["objects"].to_dicts)
    return doc
