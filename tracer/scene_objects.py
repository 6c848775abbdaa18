"""The scene document's objects, one pydantic model per type (scene-v1 ``objects``).

A scene's objects are held as arrays (tracer/object_table.py): these models validate the few
objects the array checks cannot vouch for (so that every error reads as pydantic's), and are what
``scene.objects[i]`` returns.
"""

from typing import Annotated, Literal, get_args

from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    Strict,
    model_validator,
)

from .scene_errors import semantic
from .scene_fields import (
    MAX_ISSUES,
    Face,
    NonNegFloat,
    PositiveFloat,
    Vec3,
    _relative_path,
    _scale,
    _sub,
    _zero_length,
)

__all__ = [
    "OBJECT_TYPES",
    "Cone",
    "Mesh",
    "MeshTransform",
    "Object",
    "Plane",
    "Polygon",
    "Sphere",
    "Triangles",
]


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
                    if count <= MAX_ISSUES:
                        issues.append(
                            (
                                f"faces.{i}.{j}",
                                f"vertex index {idx} is out of range "
                                f"(there are {n} vertices, indices 0..{n - 1})",
                            )
                        )
        if count > MAX_ISSUES:
            issues.append(("faces", f"... and {count - MAX_ISSUES} more indices out of range"))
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
