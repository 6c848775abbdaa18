"""The scene document, version 1 (``rayfarm/scene@1``): models, loading, hashing.

The contract is ``scene-v1.md``. Every model forbids unknown keys and non-finite numbers and is
frozen. Structural errors come from pydantic; semantic ones (zero-length vectors, a camera looking
along its up vector, non-planar polygons, unknown materials, ...) from model validators. Both are
turned into one :class:`SceneError` whose entries name the dotted path of the offending field,
e.g. ``objects.2.material: unknown material 'glas' (known: floor, glass, mirror)``.
"""

import difflib
import functools
import hashlib
import json
import math
import os
import re
import types
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path, PurePosixPath, PureWindowsPath
from typing import Annotated, Any, Literal, Union, get_args, get_origin

import numpy as np
from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    PrivateAttr,
    Strict,
    ValidationError,
    model_serializer,
    model_validator,
)
from pydantic_core import PydanticCustomError

__all__ = [
    "FORMAT",
    "Camera",
    "Checker",
    "Cone",
    "Image",
    "Light",
    "Material",
    "Mesh",
    "MeshTransform",
    "Object",
    "Plane",
    "Polygon",
    "Scene",
    "SceneError",
    "Sphere",
    "Triangles",
    "canonical_json",
    "load_scene",
    "mesh_files",
    "scene_hash",
]

FORMAT = "rayfarm/scene@1"
_SEMANTIC = "scene_semantic"  # pydantic error type carrying (sub-location, message) pairs
_MAX_ISSUES = 10  # per validator, so a huge broken mesh does not produce a huge report
_MAX_LINES = 50  # lines printed by SceneError.__str__


# -- errors ----------------------------------------------------------------------------------------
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


def _semantic(issues: Sequence[tuple[str, str]]) -> PydanticCustomError:
    """A validation error for several (sub-location, message) pairs below the validated model."""
    summary = "; ".join(f"{loc}: {msg}" if loc else msg for loc, msg in issues)
    return PydanticCustomError(_SEMANTIC, "{summary}", {"summary": summary, "issues": list(issues)})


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
            raise _semantic([(sub, f"expected a positive number, got {x!r}")])
        x = float(x)
        if not math.isfinite(x):
            raise _semantic([(sub, f"must be a finite number, got {x}")])
        if x <= 0:
            raise _semantic([(sub, f"must be > 0, got {x:g}")])
        return x

    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, list | tuple):
        if len(value) != 3:
            raise _semantic([("", f"expected a number or a list of 3 numbers, got {len(value)}")])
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


# -- models ----------------------------------------------------------------------------------------
class Camera(BaseModel):
    """Pinhole camera: the seeds' eye, look_at, up and vertical field of view in degrees."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    eye: Vec3
    look_at: Vec3
    up: Vec3
    fov_y_deg: Annotated[Float, Field(gt=0, lt=180)]

    @model_validator(mode="after")
    def _check(self) -> "Camera":
        issues = []
        if _zero_length(self.up):
            issues.append(("up", "must not be a zero-length vector"))
        view = _sub(self.eye, self.look_at)
        if _zero_length(view):
            issues.append(("look_at", f"must differ from camera.eye (both are {list(self.eye)})"))
        if not issues and math.hypot(*_cross(_unit(self.up), _unit(view))) < 1e-9:
            issues.append(
                ("up", "is parallel to the view direction (eye - look_at); pick another up vector")
            )
        if issues:
            raise _semantic(issues)
        return self


class Adaptive(BaseModel):
    """Adaptive sampling (``image.adaptive``, see tracer/adaptive.py): ``min_spp`` samples in every
    pixel, then rounds that double a pixel's count, up to ``max_spp``, while its estimated error
    (the spread of its samples over their count, linear RGB; after the first pass the contrast
    with its eight neighbours too) exceeds ``threshold``. 0 samples every pixel to max_spp."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    min_spp: Annotated[Int, Field(ge=2)] = 4  # two samples at least: the variance needs them
    max_spp: Annotated[Int, Field(ge=2)] = 64
    threshold: NonNegFloat = 0.01

    @model_validator(mode="after")
    def _check(self) -> "Adaptive":
        if self.max_spp < self.min_spp:
            msg = f"must be >= min_spp ({self.min_spp}), got {self.max_spp}"
            raise _semantic([("max_spp", msg)])
        return self


class Image(BaseModel):
    """Output size and sampling.

    ``adaptive`` (default none: ``spp`` samples in every pixel) and ``min_weight`` (default 0:
    every secondary ray the materials ask for) are extensions of scene-v1; at their defaults they
    are left out of the dump, so canonical_json and scene_hash of a v1 document do not change."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    width: Annotated[Int, Field(ge=1)]
    height: Annotated[Int, Field(ge=1)]
    spp: Annotated[Int, Field(ge=1)] = 1
    max_depth: Annotated[Int, Field(ge=0)] = 5
    seed: Annotated[Int, Field(ge=0)] = 0
    adaptive: Adaptive | None = None
    # a secondary ray is spawned only if its weight (product of kr/kt along its path) >= this
    min_weight: NonNegFloat = 0.0

    @model_validator(mode="after")
    def _check(self) -> "Image":
        if self.adaptive is not None and self.spp != 1:
            msg = (f"must be left at 1 with adaptive sampling (got {self.spp}): "
                   "adaptive.min_spp and adaptive.max_spp set the counts")  # fmt: skip
            raise _semantic([("spp", msg)])
        return self

    @model_serializer(mode="wrap")
    def _dump(self, handler: Any) -> dict[str, Any]:
        data = handler(self)
        if self.adaptive is None:
            data.pop("adaptive", None)
        if self.min_weight == 0.0:
            data.pop("min_weight", None)
        return data


class Light(BaseModel):
    """A point light (no fall-off)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    type: Literal["point"]
    position: Vec3
    color: Colour = (1.0, 1.0, 1.0)


class Checker(BaseModel):
    """Checkerboard: the second colour and the cell size."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    color: Colour
    size: PositiveFloat


class Material(BaseModel):
    """Phong + Whitted material; defaults as in the spec."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    color: Colour = (1.0, 1.0, 1.0)
    ka: NonNegFloat = 0.1
    kd: NonNegFloat = 0.9
    ks: NonNegFloat = 0.0
    shininess: NonNegFloat = 32.0
    kr: NonNegFloat = 0.0
    kt: NonNegFloat = 0.0
    ior: PositiveFloat = 1.0
    checker: Checker | None = None


class Sphere(BaseModel):
    """Analytic sphere."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    type: Literal["sphere"]
    center: Vec3
    radius: PositiveFloat
    material: str


class Plane(BaseModel):
    """Infinite plane through ``point`` with ``normal``."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    type: Literal["plane"]
    point: Vec3
    normal: Vec3
    material: str

    @model_validator(mode="after")
    def _check(self) -> "Plane":
        if _zero_length(self.normal):
            raise _semantic([("normal", "must not be a zero-length vector")])
        return self


class Cone(BaseModel):
    """Open truncated cone from ``base`` to ``apex`` (a cylinder when the radii are equal)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    type: Literal["cone"]
    base: Vec3
    base_radius: NonNegFloat
    apex: Vec3
    apex_radius: NonNegFloat
    material: str

    @model_validator(mode="after")
    def _check(self) -> "Cone":
        issues = []
        if self.base_radius == 0 and self.apex_radius == 0:
            issues.append(("apex_radius", "base_radius and apex_radius cannot both be 0"))
        if _zero_length(_sub(self.apex, self.base)):
            issues.append(("apex", "must differ from base (the cone has no axis)"))
        if issues:
            raise _semantic(issues)
        return self


class Polygon(BaseModel):
    """Planar polygon, convex or not, with a flat normal."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    type: Literal["polygon"]
    vertices: Annotated[list[Vec3], Field(min_length=3)]
    material: str

    # planarity and area are checked for all polygons at once, in Scene._check


def _raw_polygon_issues(data: Mapping) -> list[tuple[str, str]]:
    """polygon_issues of a document that failed validation, for its well-formed polygons."""
    objs = data.get("objects")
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
    issues: list[tuple[str, str]] = []
    groups: dict[int, list[tuple[int, list]]] = {}
    for item in polys:
        groups.setdefault(len(item[1]), []).append(item)
    for group in groups.values():
        idx = [i for i, _ in group]
        pts = np.asarray([v for _, v in group], dtype=np.float64)  # (k, m, 3)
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
        for k, i in enumerate(idx):
            loc = f"objects.{i}.vertices"
            if extent[k] == 0.0 or size[k] == 0.0:
                issues.append((loc, "polygon is degenerate: all vertices coincide"))
            elif area[k] <= 1e-12 * size[k] * size[k]:
                issues.append((loc, "polygon is degenerate: zero area (collinear vertices?)"))
            elif dist[k, worst[k]] > 1e-6 * size[k]:
                issues.append((loc, f"polygon vertices are not coplanar: vertex {worst[k]} is "
                               f"{dist[k, worst[k]] * extent[k]:.3g} from the best-fit plane "
                               f"(tolerance {1e-6 * size[k] * extent[k]:.3g})"))  # fmt: skip
    return issues


class Triangles(BaseModel):
    """An inline triangle mesh with optional per-vertex normals."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    type: Literal["triangles"]
    vertices: Annotated[list[Vec3], Field(min_length=3)]
    faces: Annotated[list[Face], Field(min_length=1)]
    normals: list[Vec3] | None = None
    material: str

    @model_validator(mode="after")
    def _check(self) -> "Triangles":
        n = len(self.vertices)
        issues: list[tuple[str, str]] = []
        count = 0
        for i, face in enumerate(self.faces):
            for j, idx in enumerate(face):
                if idx >= n:
                    count += 1
                    if count <= _MAX_ISSUES:
                        issues.append(
                            (
                                f"faces.{i}.{j}",
                                f"vertex index {idx} is out of range "
                                f"(there are {n} vertices, indices 0..{n - 1})",
                            )
                        )
        if count > _MAX_ISSUES:
            issues.append(("faces", f"... and {count - _MAX_ISSUES} more indices out of range"))
        if self.normals is not None:
            if len(self.normals) != n:
                issues.append(
                    ("normals", f"has {len(self.normals)} entries but there are {n} vertices")
                )
            zero = [i for i, nv in enumerate(self.normals) if _zero_length(nv)]
            issues += [(f"normals.{i}", "must not be a zero-length vector") for i in zero[:3]]
        if issues:
            raise _semantic(issues)
        return self


class MeshTransform(BaseModel):
    """scale (a number or 3), then rotate_deg about X, then Y, then Z (degrees), then translate."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    scale: Annotated[float | tuple[float, float, float], BeforeValidator(_scale)] = 1.0
    rotate_deg: Vec3 = (0.0, 0.0, 0.0)
    translate: Vec3 = (0.0, 0.0, 0.0)


class Mesh(BaseModel):
    """A mesh file (OBJ, PLY, STL, glTF/GLB) relative to the scene file."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    type: Literal["mesh"]
    path: Annotated[str, AfterValidator(_relative_path)]
    smooth: Annotated[bool, Strict()] = True
    transform: MeshTransform = MeshTransform()
    material: str


Object = Annotated[Sphere | Plane | Cone | Polygon | Triangles | Mesh, Field(discriminator="type")]
_OBJECT_TYPES: dict[str, type[BaseModel]] = {
    get_args(cls.model_fields["type"].annotation)[0]: cls
    for cls in (Sphere, Plane, Cone, Polygon, Triangles, Mesh)
}


class Scene(BaseModel):
    """A whole scene-v1 document. ``base_dir`` (not part of the document) resolves mesh paths."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    format: Literal["rayfarm/scene@1"]
    camera: Camera
    image: Image
    background: Colour
    ambient: Colour
    lights: list[Light]
    materials: dict[Annotated[str, Field(min_length=1)], Material]
    objects: list[Object]

    _base_dir: Path | None = PrivateAttr(default=None)

    @model_validator(mode="after")
    def _check(self) -> "Scene":
        known = f"known: {', '.join(sorted(self.materials))}" if self.materials else "none defined"
        issues = [
            (f"objects.{i}.material", f"unknown material {obj.material!r} ({known})")
            for i, obj in enumerate(self.objects)
            if obj.material not in self.materials
        ]
        issues += polygon_issues(
            [(i, obj.vertices) for i, obj in enumerate(self.objects) if obj.type == "polygon"]
        )
        if issues:
            raise _semantic(issues[: _MAX_ISSUES * 5])
        return self

    @property
    def base_dir(self) -> Path | None:
        """The folder mesh paths are relative to (the scene file's folder), or None."""
        return self._base_dir

    def with_base_dir(self, base_dir: str | os.PathLike[str] | None) -> "Scene":
        """A copy of this scene whose mesh paths resolve against ``base_dir``."""
        scene = self.model_copy()
        scene._base_dir = None if base_dir is None else Path(base_dir)
        return scene

    def with_image(self, **overrides: Any) -> "Scene":
        """A copy with image fields replaced (``None`` values are ignored), validated.

        E.g. ``scene.with_image(width=320, spp=4)``; raises SceneError for ``width=0``.
        """
        changes = {k.replace("-", "_"): v for k, v in overrides.items() if v is not None}
        if not changes:
            return self
        try:
            image = Image.model_validate({**self.image.model_dump(), **changes})
        except ValidationError as exc:
            raise SceneError(_convert_errors(exc, prefix=("image",))) from None
        return self.model_copy(update={"image": image})

    def mesh_path(self, index: int) -> Path:
        """The resolved file of ``objects[index]`` (a mesh); it must lie inside ``base_dir``."""
        obj = self.objects[index]
        loc = f"objects.{index}.path"
        if not isinstance(obj, Mesh):
            raise SceneError.at(f"objects.{index}", f"is a {obj.type}, not a mesh")
        if self._base_dir is None:
            raise SceneError.at(
                loc, "cannot resolve the mesh path: the scene has no base folder (pass base_dir)"
            )
        base = self._base_dir.resolve()
        path = (base / obj.path).resolve()
        if not path.is_relative_to(base):
            raise SceneError.at(loc, f"{obj.path!r} resolves outside the scene folder")
        return path


# -- pydantic errors -> SceneError -----------------------------------------------------------------
def _clean_loc(loc: Sequence[int | str]) -> tuple[int | str, ...]:
    """Drop the tag pydantic inserts for the object union: objects.2.sphere.radius -> ..2.radius."""
    out: list[int | str] = []
    for i, part in enumerate(loc):
        if (
            i >= 2
            and loc[i - 2] == "objects"
            and isinstance(loc[i - 1], int)
            and part in _OBJECT_TYPES
        ):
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


def _model_at(loc: Sequence[int | str]) -> type[BaseModel] | None:
    """The model class found at a raw pydantic location (tags included), starting at Scene."""
    tp: Any = Scene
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
        elif origin in (Union, types.UnionType) and part in _OBJECT_TYPES:
            tp = _OBJECT_TYPES[str(part)]
        else:
            return None
    tp = _unwrap(tp)
    return tp if isinstance(tp, type) and issubclass(tp, BaseModel) else None


def _friendly(err: Mapping[str, Any], raw_loc: tuple[int | str, ...]) -> str:
    kind, msg = err["type"], err["msg"]
    if kind == "extra_forbidden":
        key = str(raw_loc[-1]) if raw_loc else "?"
        model = _model_at(raw_loc[:-1])
        allowed = list(model.model_fields) if model else []
        close = difflib.get_close_matches(key, allowed, n=1)
        if close:
            return f"unknown key {key!r} (did you mean {close[0]!r}?)"
        return f"unknown key {key!r}" + (f" (allowed: {', '.join(allowed)})" if allowed else "")
    if kind == "missing":
        return "required field is missing"
    if kind in ("union_tag_invalid", "union_tag_not_found"):
        known = ", ".join(_OBJECT_TYPES)
        if kind == "union_tag_not_found":
            return f"missing object type (one of: {known})"
        return f"unknown object type {err.get('ctx', {}).get('tag')!r} (known: {known})"
    if kind == "float_type":
        return f"expected a number, got {err.get('input')!r}"
    if kind == "finite_number":
        return f"must be a finite number, got {err.get('input')!r}"
    return msg


def _convert_errors(exc: ValidationError, prefix: tuple[int | str, ...] = ()) -> list[dict]:
    out: list[dict] = []
    for err in exc.errors(include_url=False):
        raw = prefix + tuple(err["loc"])
        loc = _clean_loc(raw)
        if err["type"] == _SEMANTIC:
            out += [{"loc": _join(loc, sub), "msg": m} for sub, m in err["ctx"]["issues"]]
            continue
        if err["type"] in ("union_tag_invalid", "union_tag_not_found"):
            loc = loc + ("type",)
        out.append({"loc": _join(loc), "msg": _friendly(err, raw)})
    return out


# -- parsing ---------------------------------------------------------------------------------------
@functools.cache
def _yaml_loader() -> type:
    """SafeLoader reading ``1e3`` and ``4.5e1`` as numbers (YAML 1.2), rejecting duplicate keys.
    Made (and yaml imported) on the first YAML scene: JSON and NFF never pay for it."""
    import yaml

    class YamlLoader(yaml.SafeLoader):
        def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
            seen: set[str] = set()
            for key_node, _ in node.value:
                if isinstance(key_node, yaml.ScalarNode) and key_node.value != "<<":
                    if key_node.value in seen:
                        raise yaml.constructor.ConstructorError(
                            "while constructing a mapping",
                            node.start_mark,
                            f"found duplicate key {key_node.value!r}",
                            key_node.start_mark,
                        )
                    seen.add(key_node.value)
            return super().construct_mapping(node, deep=deep)

    YamlLoader.add_implicit_resolver(
        "tag:yaml.org,2002:float",
        re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
        list("-+0123456789"),
    )
    return YamlLoader


class _DuplicateKey(ValueError):
    pass


def _json_pairs(pairs: list[tuple[str, Any]]) -> dict:
    out: dict = {}
    for key, value in pairs:
        if key in out:
            raise _DuplicateKey(key)
        out[key] = value
    return out


def _parse_json(text: str, name: str) -> Any:
    try:
        return json.loads(text, object_pairs_hook=_json_pairs)
    except json.JSONDecodeError as exc:
        raise SceneError.at(
            name, f"invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}"
        ) from None
    except _DuplicateKey as exc:
        raise SceneError.at(name, f"invalid JSON: duplicate key {exc.args[0]!r}") from None


def _parse_yaml(text: str, name: str) -> Any:
    import yaml

    try:
        return yaml.load(text, Loader=_yaml_loader())  # a SafeLoader subclass
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        what = exc.problem or exc.context or "syntax error"
        raise SceneError.at(name, f"invalid YAML{where}: {what}") from None
    except yaml.YAMLError as exc:
        raise SceneError.at(name, f"invalid YAML: {exc}") from None


def _parse_text(text: str, kind: str | None, name: str) -> Any:
    if kind == "json":
        return _parse_json(text, name)
    if kind == "yaml":
        return _parse_yaml(text, name)
    if text.lstrip().startswith("{"):
        try:
            return _parse_json(text, name)
        except SceneError as json_error:  # maybe a YAML flow mapping
            try:
                return _parse_yaml(text, name)
            except SceneError:
                raise json_error from None
    return _parse_yaml(text, name)


def _decode(data: bytes, name: str) -> str:
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise SceneError.at(name, f"not UTF-8 text (bad byte at offset {exc.start})") from None


_SUFFIXES = {".json": "json", ".yaml": "yaml", ".yml": "yaml"}


def _is_path(source: str) -> bool:
    if "\n" in source or source.lstrip().startswith("{"):
        return False
    if Path(source).suffix.lower() in _SUFFIXES:
        return True
    try:
        return Path(source).is_file()
    except (OSError, ValueError):
        return False


def load_scene(
    source: str | os.PathLike[str] | bytes | Mapping[str, Any],
    base_dir: str | os.PathLike[str] | None = None,
    *,
    kind: str | None = None,
) -> Scene:
    """Load and validate a scene-v1 document.

    ``source`` is a path (``.json``, ``.yaml``, ``.yml``, ``.nff``), a dict, or the document itself
    as str or bytes (JSON, YAML or NFF); a str is taken as a path when it is one line ending in one
    of those suffixes or naming an existing file. ``kind`` ('json', 'yaml' or 'nff') overrides the
    suffix or the detection; without it, text is NFF when it starts (after comments) with ``v``
    and ``from``, or with an NFF entity letter and a number (see tracer.loaders.nff). For a path,
    ``base_dir`` defaults to the file's folder. Any problem raises :class:`SceneError`.
    """
    # NFF (tracer.loaders.nff): explicit kind, a .nff suffix, or NFF-looking text
    if kind not in (None, "json", "yaml", "nff"):
        raise ValueError(f"load_scene: kind must be 'json', 'yaml' or 'nff', not {kind!r}")
    relocate = None  # NFF only: adds line numbers to validation errors

    def parse(text: str, text_kind: str | None) -> Any:
        nonlocal relocate
        from .loaders.nff import looks_like_nff, parse_nff_located

        if text_kind == "nff" or (text_kind is None and looks_like_nff(text)):
            doc, relocate = parse_nff_located(text, name)
            return doc
        return _parse_text(text, text_kind, name)

    def nff_path(s: str) -> bool:
        return "\n" not in s and s.strip().lower().endswith(".nff")

    name = "document"
    if isinstance(source, Scene):
        return source if base_dir is None else source.with_base_dir(base_dir)
    if isinstance(source, Mapping):
        data: Any = source
    elif isinstance(source, bytes | bytearray | memoryview):
        data = parse(_decode(bytes(source), name), kind)
    elif isinstance(source, os.PathLike) or (
        isinstance(source, str) and (_is_path(source) or nff_path(source))
    ):
        path = Path(source)
        name = str(path)
        path_kind = kind or ("nff" if path.suffix.lower() == ".nff" else None)
        path_kind = path_kind or _SUFFIXES.get(path.suffix.lower())
        if path_kind is None:
            raise SceneError.at(
                name, "unsupported scene file type (use .json, .yaml, .yml or .nff)"
            )
        try:
            raw = path.read_bytes()
        except FileNotFoundError:
            raise SceneError.at(name, "scene file not found") from None
        except OSError as exc:
            raise SceneError.at(
                name, f"cannot read the scene file: {exc.strerror or exc}"
            ) from None
        data = parse(_decode(raw, name), path_kind)
        if base_dir is None:
            base_dir = path.absolute().parent
    elif isinstance(source, str):
        data = parse(source, kind)
    else:
        raise TypeError(f"load_scene: unsupported source type {type(source).__name__}")

    if not isinstance(data, Mapping):
        got = "an empty document" if data is None else f"a {type(data).__name__}"
        raise SceneError.at(name, f"the scene must be a JSON/YAML object (mapping), got {got}")
    try:
        scene = Scene.model_validate(dict(data))
    except ValidationError as exc:
        errors = _convert_errors(exc)
        # the batched polygon checks run after field validation: report them with the rest
        known = {e["loc"] for e in errors}
        errors += [{"loc": loc, "msg": msg} for loc, msg in _raw_polygon_issues(data)
                   if loc not in known]  # fmt: skip
        raise SceneError(relocate(errors) if relocate else errors) from None
    if base_dir is not None:
        scene._base_dir = Path(base_dir)
    return scene


# -- canonical form and hash -----------------------------------------------------------------------
def canonical_json(scene: Scene) -> bytes:
    """The document with every default filled in, as sorted-key, whitespace-free UTF-8 JSON."""
    doc = scene.model_dump(mode="json")
    return json.dumps(
        doc, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False
    ).encode("utf-8")


def _gltf_buffers(path: Path) -> list[Path]:
    """External buffer files referenced by a .gltf file (they hold its geometry)."""
    from urllib.parse import unquote

    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return []  # unreadable: load_mesh reports it
    out = []
    for buf in doc.get("buffers", []) if isinstance(doc, dict) else []:
        uri = buf.get("uri") if isinstance(buf, dict) else None
        if isinstance(uri, str) and uri and not uri.startswith("data:") and "://" not in uri:
            out.append((path.parent / unquote(uri)).resolve())
    return out


def mesh_files(scene: Scene) -> list[tuple[str, Path]]:
    """Every file the scene's meshes read, as (location, resolved path), in document order.

    Includes the external buffers of ``.gltf`` files. Raises SceneError if a mesh path cannot be
    resolved (no ``base_dir``, or it leaves the scene folder).
    """
    out: list[tuple[str, Path]] = []
    for i, obj in enumerate(scene.objects):
        if isinstance(obj, Mesh):
            path = scene.mesh_path(i)
            out.append((f"objects.{i}.path", path))
            if path.suffix.lower() == ".gltf":
                out += [(f"objects.{i}.path", p) for p in _gltf_buffers(path)]
    return out


def scene_hash(scene: Scene) -> str:
    """sha256 hex of :func:`canonical_json` followed by every mesh file's bytes.

    Each file is framed as ``NUL name NUL length(8 bytes, big-endian) bytes`` with its name
    relative to ``base_dir``; a scene without meshes hashes to sha256(canonical_json(scene)).
    """
    h = hashlib.sha256(canonical_json(scene))
    base = scene.base_dir.resolve() if scene.base_dir is not None else None
    for loc, path in mesh_files(scene):
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise SceneError.at(
                loc, f"cannot read mesh file '{path}': {exc.strerror or exc}"
            ) from None
        rel = path.relative_to(base) if base and path.is_relative_to(base) else path
        h.update(b"\0" + rel.as_posix().encode("utf-8") + b"\0")
        h.update(len(data).to_bytes(8, "big"))
        h.update(data)
    return h.hexdigest()
