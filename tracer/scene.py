"""The scene document, version 1 (``rayfarm/scene@1``): the models.

The contract is ``scene-v1.md`` (docs/scene-format.md for users). Every model forbids unknown keys
and non-finite numbers and is frozen. Structural errors come from pydantic; semantic ones
(zero-length vectors, a camera looking along its up vector, non-planar polygons, unknown
materials, ...) from model validators; tracer/scene_errors.py turns both into one
:class:`SceneError` whose entries name the dotted path of the offending field. Reading
documents (JSON, YAML, NFF) is tracer/loading.py; a scene's identity (canonical form, hash)
tracer/identity.py.
"""

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path, PurePosixPath, PureWindowsPath
from typing import Annotated, Any, Literal, get_args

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

from .scene_errors import SceneError, convert_errors, semantic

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
]

FORMAT = "rayfarm/scene@1"
_MAX_ISSUES = 10  # per validator, so a huge broken mesh does not produce a huge report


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
            raise semantic(issues)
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
            raise semantic([("max_spp", msg)])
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
            raise semantic([("spp", msg)])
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
            raise semantic([("normal", "must not be a zero-length vector")])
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
            raise semantic(issues)
        return self


class Polygon(BaseModel):
    """Planar polygon, convex or not, with a flat normal."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    type: Literal["polygon"]
    vertices: Annotated[list[Vec3], Field(min_length=3)]
    material: str

    # planarity and area are checked for all polygons at once, in Scene._check


def raw_polygon_issues(data: Mapping) -> list[tuple[str, str]]:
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
            raise semantic(issues)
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
OBJECT_TYPES: dict[str, type[BaseModel]] = {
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
            raise semantic(issues[: _MAX_ISSUES * 5])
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
            raise SceneError(convert_errors(exc, Scene, OBJECT_TYPES, prefix=("image",))) from None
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
