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
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PlainSerializer,
    PlainValidator,
    PrivateAttr,
    SerializationInfo,
    ValidationError,
    model_serializer,
    model_validator,
)

from .object_table import (
    ObjectTable,
    polygon_issues,
    raw_polygon_issues,
    table_polygon_issues,
    validate_objects,
)
from .scene_errors import SceneError, convert_errors, semantic
from .scene_fields import (
    MAX_ISSUES,
    Colour,
    Float,
    Int,
    NonNegFloat,
    PositiveFloat,
    Vec3,
    _cross,
    _sub,
    _unit,
    _zero_length,
)
from .scene_objects import (
    OBJECT_TYPES,
    Cone,
    Mesh,
    MeshTransform,
    Object,
    Plane,
    Polygon,
    Sphere,
    Triangles,
)

__all__ = [
    "FORMAT",
    "Camera",
    "Caustics",
    "Checker",
    "Cone",
    "Image",
    "Light",
    "Material",
    "Mesh",
    "MeshTransform",
    "Object",
    "ObjectTable",
    "OBJECT_TYPES",
    "Plane",
    "Polygon",
    "Radiosity",
    "Scene",
    "SceneError",
    "Sphere",
    "Triangles",
    "polygon_issues",
    "raw_polygon_issues",
]

FORMAT = "rayfarm/scene@1"
_MAX_ISSUES = MAX_ISSUES


def _dump_objects(table: ObjectTable, info: SerializationInfo) -> list[dict]:
    return table.dump(mode=info.mode, exclude_none=info.exclude_none)


# validated as arrays (tracer/object_table.py), dumped as the document's list of objects
Objects = Annotated[ObjectTable, PlainValidator(validate_objects), PlainSerializer(_dump_objects)]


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
    # extension (scene-v1 "light beyond Whitted"): radiance the surface emits; left out of the
    # dump at its default, so canonical_json and scene_hash of a v1 document do not change
    emission: Colour = (0.0, 0.0, 0.0)

    @model_serializer(mode="wrap")
    def _dump(self, handler: Any) -> dict[str, Any]:
        data = handler(self)
        if self.emission == (0.0, 0.0, 0.0):
            data.pop("emission", None)
        return data


class Radiosity(BaseModel):
    """Diffuse interreflection (scene-v1 extension, tracer/radiosity.py): patches of about
    ``patch_size`` (scene units; default none: 1/50 of the largest side of the scene's bounding
    box), light bounced ``bounces`` times between them."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    patch_size: PositiveFloat | None = None
    bounces: Annotated[Int, Field(ge=0)] = 8

    @model_serializer(mode="wrap")
    def _dump(self, handler: Any) -> dict[str, Any]:
        data = handler(self)
        if self.patch_size is None:
            data.pop("patch_size", None)
        return data


class Caustics(BaseModel):
    """Light focused by mirrors and glass onto diffuse surfaces (scene-v1 extension,
    tracer/caustics.py): ``photons`` shot from the point lights toward the specular objects, their
    density estimated within ``radius`` (scene units; default none: 1/100 of the largest side of
    the scene's bounding box)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    photons: Annotated[Int, Field(ge=1)] = 100_000
    radius: PositiveFloat | None = None

    @model_serializer(mode="wrap")
    def _dump(self, handler: Any) -> dict[str, Any]:
        data = handler(self)
        if self.radius is None:
            data.pop("radius", None)
        return data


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
    objects: Objects
    radiosity: Radiosity | None = None  # extension: left out of the dump when absent
    caustics: Caustics | None = None  # extension: left out of the dump when absent

    _base_dir: Path | None = PrivateAttr(default=None)

    @model_validator(mode="after")
    def _check(self) -> "Scene":
        known = f"known: {', '.join(sorted(self.materials))}" if self.materials else "none defined"
        unknown = sorted(self.objects.used_material_names() - set(self.materials))
        issues = []
        if unknown:  # rare: visit the objects
            names = self.objects.material_names()
            issues = [(f"objects.{i}.material", f"unknown material {name!r} ({known})")
                      for i, name in enumerate(names) if name not in self.materials]  # fmt: skip
        issues += table_polygon_issues(self.objects)  # every polygon is a row of the table
        if issues:
            raise semantic(issues[: _MAX_ISSUES * 5])
        return self

    @model_serializer(mode="wrap")
    def _dump(self, handler: Any) -> dict[str, Any]:
        data = handler(self)
        if self.radiosity is None:
            data.pop("radiosity", None)
        if self.caustics is None:
            data.pop("caustics", None)
        return data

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
