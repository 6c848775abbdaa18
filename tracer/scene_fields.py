"""The scene document's field types: numbers, vectors, colours, indices, mesh paths.

Shared by the object models (tracer/scene_objects.py) and the document's other models
(tracer/scene.py); pydantic checks them in its core where it can (no Python call per number).
"""

import math
from collections.abc import Sequence
from pathlib import PurePosixPath, PureWindowsPath
from typing import Annotated, Any

import numpy as np
from pydantic import AfterValidator, BeforeValidator, Field, Strict
from pydantic_core import PydanticCustomError

from .scene_errors import semantic

MAX_ISSUES = 10  # per validator, so a huge broken mesh does not produce a huge report


# -- field types -----------------------------------------------------------------------------------
def _number(value: Any) -> Any:
    """Refuse booleans and strings where a number is expected (pydantic would coerce them)."""
    if isinstance(value, bool | str | bytes):
        raise PydanticCustomError(
            "number_type", "expected a number, got {got}", {"got": repr(value)}
        )
    return value


def _triple(value: Any) -> Any:
    """Require exactly three items (a clearer message than pydantic's tuple errors)."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, list | tuple):
        if len(value) == 3:
            return value
        got = f"{len(value)} items"
    else:
        got = repr(value) if isinstance(value, int | float | str) else type(value).__name__
    raise PydanticCustomError("vec3", "expected a list of 3 numbers, got {got}", {"got": got})


def _nonnegative_colour(value: tuple[float, float, float]) -> tuple[float, float, float]:
    if min(value) < 0:
        raise PydanticCustomError(
            "colour", "colour components must be >= 0, got {got}", {"got": list(value)}
        )
    return value


# strict float is _number's rule (ints accepted; bools, strings, bytes refused) in pydantic's core,
# without a Python call per number: 3x faster validation of NFF scenes of 9,000 polygons
Float = Annotated[float, Strict()]
Int = Annotated[int, BeforeValidator(_number)]
PositiveFloat = Annotated[Float, Field(gt=0)]
NonNegFloat = Annotated[Float, Field(ge=0)]
Vec3 = Annotated[tuple[Float, Float, Float], BeforeValidator(_triple)]
Colour = Annotated[Vec3, AfterValidator(_nonnegative_colour)]
Index = Annotated[Int, Field(ge=0)]
Face = Annotated[tuple[Index, Index, Index], BeforeValidator(_triple)]


def _scale(value: Any) -> Any:
    """``transform.scale``: one positive number or three (kept in the form given)."""

    def positive(x: Any, sub: str) -> float:
        if isinstance(x, bool) or not isinstance(x, int | float):
            raise semantic([(sub, f"expected a positive number, got {x!r}")])
        x = float(x)
        if not math.isfinite(x):
            raise semantic([(sub, f"must be a finite number, got {x}")])
        if x <= 0:
            raise semantic([(sub, f"must be > 0, got {x:g}")])
        return x

    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, list | tuple):
        if len(value) != 3:
            raise semantic([("", f"expected a number or a list of 3 numbers, got {len(value)}")])
        return tuple(positive(x, str(i)) for i, x in enumerate(value))
    return positive(value, "")


def _relative_path(value: str) -> str:
    """A mesh path must be relative, '/'-separated and stay inside the scene folder."""

    def bad(msg: str) -> PydanticCustomError:
        return PydanticCustomError("mesh_path", "{msg}", {"msg": msg})

    if not value.strip():
        raise bad("must not be empty")
    if "\x00" in value:
        raise bad("must not contain NUL characters")
    if "\\" in value:
        raise bad(f"use '/' as the path separator, not '\\' (got {value!r})")
    if value.startswith("/") or PureWindowsPath(value).drive:
        raise bad(f"must be relative to the scene folder, not absolute (got {value!r})")
    if ".." in PurePosixPath(value).parts:
        raise bad(f"must stay inside the scene folder; '..' is not allowed (got {value!r})")
    return value


# -- small vector helpers (the validators run before any numpy array exists) ----------------------
def _sub(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float]:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _cross(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float]:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _unit(a: Sequence[float]) -> tuple[float, float, float]:
    n = math.hypot(*a)
    return (a[0] / n, a[1] / n, a[2] / n)


def _zero_length(a: Sequence[float]) -> bool:
    """True for vectors that are zero, or so short that squaring underflows (cannot normalise)."""
    return a[0] * a[0] + a[1] * a[1] + a[2] * a[2] == 0.0
