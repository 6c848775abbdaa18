"""Scene errors: one :class:`SceneError` for every problem, each entry naming its field's path.

Structural errors come from pydantic, semantic ones (zero-length vectors, non-planar polygons,
unknown materials, ...) from the models' validators as one pydantic error carrying several
(sub-location, message) pairs (:func:`semantic`). :func:`convert_errors` turns both into entries
like ``objects.2.material: unknown material 'glas' (known: floor, glass, mirror)``.
"""

import difflib
import types
from collections.abc import Iterable, Mapping, Sequence
from typing import Annotated, Any, Union, get_args, get_origin

from pydantic import BaseModel, ValidationError
from pydantic_core import PydanticCustomError

SEMANTIC = "scene_semantic"  # pydantic error type carrying (sub-location, message) pairs
_MAX_LINES = 50  # lines printed by SceneError.__str__


class SceneError(ValueError):
    """An invalid scene: ``.errors`` is a list of ``{"loc": "objects.3.material", "msg": ...}``."""

    def __init__(self, errors: Sequence[Mapping[str, Any]] | str) -> None:
        if isinstance(errors, str):
            errors = [{"loc": "", "msg": errors}]
        self.errors: list[dict[str, str]] = [
            {"loc": str(e.get("loc", "")), "msg": str(e["msg"])} for e in errors
        ]
        super().__init__(self.errors)

    @classmethod
    def at(cls, loc: str, msg: str) -> "SceneError":
        """A SceneError with a single entry."""
        return cls([{"loc": loc, "msg": msg}])

    def __str__(self) -> str:
        lines = [f"{e['loc']}: {e['msg']}" if e["loc"] else e["msg"] for e in self.errors]
        if len(lines) > _MAX_LINES:
            lines = lines[:_MAX_LINES] + [f"... and {len(lines) - _MAX_LINES} more errors"]
        return "\n".join(lines)


def semantic(issues: Sequence[tuple[str, str]]) -> PydanticCustomError:
    """A validation error for several (sub-location, message) pairs below the validated model."""
    summary = "; ".join(f"{loc}: {msg}" if loc else msg for loc, msg in issues)
    return PydanticCustomError(SEMANTIC, "{summary}", {"summary": summary, "issues": list(issues)})


# -- pydantic errors -> SceneError -----------------------------------------------------------------
# `root` is the document's model (Scene) and `kinds` its object types by tag ("sphere": Sphere,
# ...): passed in, so that this module sits below the models it reports on.
def _clean_loc(loc: Sequence[int | str], kinds: Mapping[str, type]) -> tuple[int | str, ...]:
    """Drop the tag pydantic inserts for the object union: objects.2.sphere.radius -> ..2.radius."""
    out: list[int | str] = []
    for i, part in enumerate(loc):
        if i >= 2 and loc[i - 2] == "objects" and isinstance(loc[i - 1], int) and part in kinds:
            continue
        out.append(part)
    return tuple(out)


def _join(*parts: Iterable[int | str] | str) -> str:
    flat: list[str] = []
    for p in parts:
        if isinstance(p, str):
            flat.extend(s for s in p.split(".") if s)
        else:
            flat.extend(str(s) for s in p)
    return ".".join(flat)


def _unwrap(tp: Any) -> Any:
    """Strip Annotated and Optional from a type."""
    while True:
        origin = get_origin(tp)
        if origin is Annotated:
            tp = get_args(tp)[0]
        elif origin in (Union, types.UnionType):
            members = [a for a in get_args(tp) if a is not type(None)]
            if len(members) != 1:
                return tp
            tp = members[0]
        else:
            return tp


def _model_at(
    loc: Sequence[int | str], root: type[BaseModel], kinds: Mapping[str, type]
) -> type[BaseModel] | None:
    """The model class found at a raw pydantic location (tags included), starting at root."""
    tp: Any = root
    for part in loc:
        tp = _unwrap(tp)
        origin = get_origin(tp)
        if isinstance(tp, type) and issubclass(tp, BaseModel):
            field = tp.model_fields.get(str(part))
            if field is None:
                return None
            tp = field.annotation
        elif origin in (list, tuple) and isinstance(part, int):
            tp = get_args(tp)[0]
        elif origin is dict:
            tp = get_args(tp)[1]
        elif origin in (Union, types.UnionType) and part in kinds:
            tp = kinds[str(part)]
        else:
            return None
    tp = _unwrap(tp)
    return tp if isinstance(tp, type) and issubclass(tp, BaseModel) else None


def _friendly(
    err: Mapping[str, Any],
    raw_loc: tuple[int | str, ...],
    root: type[BaseModel],
    kinds: Mapping[str, type],
) -> str:
    kind, msg = err["type"], err["msg"]
    if kind == "extra_forbidden":
        key = str(raw_loc[-1]) if raw_loc else "?"
        model = _model_at(raw_loc[:-1], root, kinds)
        allowed = list(model.model_fields) if model else []
        close = difflib.get_close_matches(key, allowed, n=1)
        if close:
            return f"unknown key {key!r} (did you mean {close[0]!r}?)"
        return f"unknown key {key!r}" + (f" (allowed: {', '.join(allowed)})" if allowed else "")
    if kind == "missing":
        return "required field is missing"
    if kind in ("union_tag_invalid", "union_tag_not_found"):
        known = ", ".join(kinds)
        if kind == "union_tag_not_found":
            return f"missing object type (one of: {known})"
        return f"unknown object type {err.get('ctx', {}).get('tag')!r} (known: {known})"
    if kind == "float_type":
        return f"expected a number, got {err.get('input')!r}"
    if kind == "finite_number":
        return f"must be a finite number, got {err.get('input')!r}"
    return msg


def convert_errors(
    exc: ValidationError,
    root: type[BaseModel],
    kinds: Mapping[str, type],
    prefix: tuple[int | str, ...] = (),
) -> list[dict]:
    """SceneError entries ({loc, msg}) for a ValidationError of `root` (or of a part of it
    found at `prefix`)."""
    out: list[dict] = []
    for err in exc.errors(include_url=False):
        raw = prefix + tuple(err["loc"])
        loc = _clean_loc(raw, kinds)
        if err["type"] == SEMANTIC:
            out += [{"loc": _join(loc, sub), "msg": m} for sub, m in err["ctx"]["issues"]]
            continue
        if err["type"] in ("union_tag_invalid", "union_tag_not_found"):
            loc = loc + ("type",)
        out.append({"loc": _join(loc), "msg": _friendly(err, raw, root, kinds)})
    return out
