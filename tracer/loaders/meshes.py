"""Triangle arrays for ``mesh`` (a file, via trimesh) and ``triangles`` (inline) scene objects.

Both return ``(vertices float64 (n, 3), faces int32 (m, 3), vertex normals float64 (n, 3) | None)``.
Mesh files are transformed as scene-v1 says: scale, then rotate X, Y, Z (degrees, about the world
axes), then translate, i.e. ``v' = Rz @ Ry @ Rx @ (S v) + t``; normals use the inverse transpose.

OBJ files with MTL materials (:func:`obj_materials`, :func:`load_obj_with_materials`,
:func:`obj_to_objects`): a scene-v1 object has one material, so a multi-material OBJ is used as
several ``triangles`` objects, one per material, with the MTL materials mapped to scene-v1 ones.
"""

import math
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..scene import Mesh, MeshTransform, Scene, SceneError, Triangles

__all__ = [
    "DEFAULT_MATERIAL",
    "load_mesh",
    "load_obj_with_materials",
    "mtl_material",
    "obj_materials",
    "obj_to_objects",
    "object_arrays",
    "parse_mtl",
    "transform_matrix",
    "triangles_arrays",
]

MeshArrays = tuple[np.ndarray, np.ndarray, np.ndarray | None]


def _cos_sin(deg: float) -> tuple[float, float]:
    """cos and sin of an angle in degrees, exact for multiples of 90."""
    r = math.fmod(deg, 360.0)
    if r % 90.0 == 0.0:
        return ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))[int(r // 90.0) % 4]
    rad = math.radians(r)
    return math.cos(rad), math.sin(rad)


def _rotation(rotate_deg: tuple[float, float, float]) -> np.ndarray:
    """Rz @ Ry @ Rx: rotate about world X first, then Y, then Z."""
    (cx, sx), (cy, sy), (cz, sz) = (_cos_sin(a) for a in rotate_deg)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]])
    ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    rz = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
    return rz @ ry @ rx


def _as_transform(transform: MeshTransform | Mapping[str, Any] | None) -> MeshTransform:
    if transform is None:
        return MeshTransform()
    if isinstance(transform, MeshTransform):
        return transform
    return MeshTransform.model_validate(transform)


def transform_matrix(transform: MeshTransform | Mapping[str, Any] | None) -> np.ndarray:
    """The 4x4 matrix of a mesh transform (translate @ Rz @ Ry @ Rx @ scale)."""
    t = _as_transform(transform)
    m = np.eye(4)
    m[:3, :3] = _rotation(t.rotate_deg) * np.broadcast_to(np.asarray(t.scale, float), 3)
    m[:3, 3] = t.translate
    return m


def _unit_rows(a: np.ndarray) -> np.ndarray:
    """Rows scaled to unit length; zero rows stay zero."""
    n = np.linalg.norm(a, axis=1, keepdims=True)
    return np.divide(a, n, out=np.zeros_like(a), where=n > 0)


def _merge_duplicates(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge vertices with identical coordinates (first occurrence order is kept)."""
    uniq, first, inverse = np.unique(v + 0.0, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")
    remap = np.empty(len(order), dtype=np.int64)
    remap[order] = np.arange(len(order))
    return uniq[order], remap[inverse.reshape(-1)][f]


def _area_weighted_normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Unit vertex normals: the sum of adjacent face normals weighted by face area.

    Where the contributions cancel (e.g. two coincident faces of opposite winding) or a vertex
    touches no face of non-zero area, the normal of an adjacent face is used, else zero.
    """
    extent = float(np.abs(v).max()) if len(v) else 0.0
    vs = v / extent if extent > 0 else v  # unit scale: no underflow for tiny meshes
    fn = np.cross(vs[f[:, 1]] - vs[f[:, 0]], vs[f[:, 2]] - vs[f[:, 0]])  # 2 * area * normal
    mag = np.linalg.norm(fn, axis=1)
    acc = np.zeros_like(vs)
    total = np.zeros(len(vs))
    for k in range(3):
        np.add.at(acc, f[:, k], fn)
        np.add.at(total, f[:, k], mag)
    normals = _unit_rows(acc)
    weak = np.linalg.norm(acc, axis=1) <= 1e-9 * total
    if weak.any():
        fallback = np.zeros_like(vs)
        order = np.argsort(mag, kind="stable")  # larger faces assigned last win
        unit_fn = _unit_rows(fn)
        for k in range(3):
            fallback[f[order, k]] = unit_fn[order]
        normals[weak] = fallback[weak]
    return normals


def _apply(
    v: np.ndarray, n: np.ndarray | None, transform: MeshTransform
) -> tuple[np.ndarray, np.ndarray | None]:
    scale = np.broadcast_to(np.asarray(transform.scale, dtype=np.float64), 3)
    rot = _rotation(transform.rotate_deg)
    v = (v * scale) @ rot.T + np.asarray(transform.translate, dtype=np.float64)
    if n is not None:
        # inverse transpose of R S is R S^-1 (R orthonormal, S diagonal)
        n = _unit_rows((n / scale) @ rot.T)
    return v, n


def _read(path: Path, where: str) -> Any:
    import trimesh  # here, not at the top: ~0.1 s that scenes without mesh files never pay

    if not path.is_file():
        raise SceneError.at(where, f"mesh file not found: {path}")
    try:
        loaded = trimesh.load(str(path), force="mesh", process=False)
        if isinstance(loaded, trimesh.Scene):  # glTF/GLB scenes: bake and concatenate
            parts = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)]
            loaded = trimesh.util.concatenate(parts) if parts else None
    except Exception as exc:  # trimesh raises many kinds of errors for bad files
        raise SceneError.at(where, f"cannot read mesh file {path}: {exc}") from exc
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise SceneError.at(where, f"mesh file {path} contains no triangles")
    return loaded


def load_mesh(
    path: str | Path,
    transform: MeshTransform | Mapping[str, Any] | None = None,
    smooth: bool = True,
    *,
    loc: str | None = None,
) -> MeshArrays:
    """Load a mesh file as (vertices, faces, vertex normals or None), transformed.

    With ``smooth``, vertices at identical positions are merged and area-weighted vertex normals
    are returned; without it, vertices are kept as stored and normals are None. ``loc`` (e.g.
    ``"objects.4"``) prefixes the location of any SceneError.
    """
    path = Path(path)
    where = f"{loc}.path" if loc else "mesh"
    mesh = _read(path, where)
    return _finish(mesh.vertices, mesh.faces, path, where, transform, smooth)


def _checked(vertices: Any, faces: Any, path: Path, where: str) -> tuple[np.ndarray, np.ndarray]:
    """(vertices float64 (n, 3), faces int64 (m, 3)), or the SceneError of a bad mesh."""
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if not np.isfinite(v).all():
        raise SceneError.at(where, f"mesh file {path} has non-finite vertex coordinates")
    if f.min() < 0 or f.max() >= len(v):
        raise SceneError.at(where, f"mesh file {path} has face indices out of range")
    return v, f


def check_meshes(scene: Scene) -> int:
    """Read every mesh file of the scene and check it as load_mesh does (triangles there,
    coordinates finite, face indices in range), with none of the rest (no merging, normals,
    transforms, and no World or BVH): what the API checks at submission, so that an upload is
    not built twice. Returns the meshes' triangle count."""
    count = 0
    for index, obj in scene.objects.models.items():
        if isinstance(obj, Mesh):
            where = f"objects.{index}.path"
            path = scene.mesh_path(index)
            mesh = _read(path, where)
            count += len(_checked(mesh.vertices, mesh.faces, path, where)[1])
    return count


def _finish(
    vertices: Any,
    faces: Any,
    path: Path,
    where: str,
    transform: MeshTransform | Mapping[str, Any] | None,
    smooth: bool,
) -> MeshArrays:
    """Checked, (smoothed,) transformed arrays of a mesh read from ``path``."""
    v, f = _checked(vertices, faces, path, where)
    normals = None
    if smooth:
        v, f = _merge_duplicates(v, f)
        normals = _area_weighted_normals(v, f)
    v, normals = _apply(v, normals, _as_transform(transform))
    return np.ascontiguousarray(v), f.astype(np.int32), normals


def triangles_arrays(obj: Triangles) -> MeshArrays:
    """A ``triangles`` object as (vertices, faces, unit vertex normals or None)."""
    v = np.asarray(obj.vertices, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(obj.faces, dtype=np.int32).reshape(-1, 3)
    n = None
    if obj.normals is not None:
        n = _unit_rows(np.asarray(obj.normals, dtype=np.float64).reshape(-1, 3))
    return v, f, n


def object_arrays(scene: Scene, index: int) -> MeshArrays:
    """Arrays of ``scene.objects[index]`` (a mesh, resolved against the scene, or triangles)."""
    obj = scene.objects[index]
    if isinstance(obj, Triangles):
        return triangles_arrays(obj)
    if isinstance(obj, Mesh):
        return load_mesh(scene.mesh_path(index), obj.transform, obj.smooth, loc=f"objects.{index}")
    raise SceneError.at(f"objects.{index}", f"is a {obj.type}, not a mesh or triangles")


# -- OBJ + MTL materials ---------------------------------------------------------------------------
DEFAULT_MATERIAL = "default"  # faces with no usemtl, or one naming a material no MTL defines

# The MTL spec's illumination models, by what rayfarm maps them to (see mtl_material):
#  0 colour on, ambient off          1 colour on, ambient on           2 highlight on
#  3 reflection on, ray trace on     4 glass on, ray-traced reflection 5 Fresnel reflection
#  6 refraction on, no Fresnel       7 refraction on, Fresnel          8 reflection, no ray trace
#  9 glass on, no ray trace          10 shadows onto invisible surfaces
_NO_HIGHLIGHT = frozenset({0, 1})
_REFLECTING = frozenset({3, 4, 5, 6, 7, 8, 9})
_TRANSMITTING = frozenset({4, 6, 7, 9})
_MTL_COLOURS = ("kd", "ks", "ka")
_MTL_NUMBERS = ("ns", "ni", "tr", "d")
_MTLLIB = re.compile(r"^[ \t]*mtllib[ \t]+(.+?)[ \t]*$", re.MULTILINE)
_USEMTL = re.compile(r"^[ \t]*usemtl[ \t]+(.+?)[ \t]*$", re.MULTILINE)
_FACE = re.compile(r"^[ \t]*f[ \t]", re.MULTILINE)


def _floats(tokens: list[str]) -> list[float] | None:
    try:
        vals = [float(t) for t in tokens]
    except ValueError:
        return None
    return vals if vals and all(math.isfinite(x) for x in vals) else None


def parse_mtl(text: str) -> dict[str, dict[str, Any]]:
    """An MTL file's text → ``{material name: {statement: value}}``, statements lower-cased.

    Kept: ``Kd``, ``Ks``, ``Ka`` as (r, g, b) (one number means grey; the ``spectral`` and
    ``xyz`` forms are skipped), ``Ns``, ``Ni``, ``Tr``, ``d`` (its ``-halo`` flag dropped) as
    floats and ``illum`` as an int. ``#`` starts a comment; statements before the first
    ``newmtl``, unknown statements and malformed numbers are ignored; a statement given twice in
    one material keeps its last value.
    """
    out: dict[str, dict[str, Any]] = {}
    current: dict[str, Any] | None = None
    for raw in text.splitlines():
        parts = raw.split("#", 1)[0].split(None, 1)
        if not parts:
            continue
        key = parts[0].lower()
        rest = parts[1].strip() if len(parts) > 1 else ""
        if key == "newmtl":
            current = out.setdefault(rest, {}) if rest else None
            continue
        if current is None:
            continue
        tokens = rest.split()
        if key in _MTL_COLOURS:
            if tokens and tokens[0].lower() in ("spectral", "xyz"):
                continue
            vals = _floats(tokens[:3])
            if vals is not None and len(vals) in (1, 3):
                current[key] = tuple(vals * 3 if len(vals) == 1 else vals)
        elif key in _MTL_NUMBERS:
            if key == "d" and tokens and tokens[0].lower() == "-halo":
                tokens = tokens[1:]
            vals = _floats(tokens[:1])
            if vals is not None:
                current[key] = vals[0]
        elif key == "illum":
            vals = _floats(tokens[:1])
            if vals is not None:
                current[key] = int(vals[0])
    return out


def _mean(rgb: Any) -> float:
    """Mean of a colour; a grey's value exactly (no 0.2 + 0.2 + 0.2 rounding)."""
    vals = [float(x) for x in rgb]
    return vals[0] if min(vals) == max(vals) else math.fsum(vals) / len(vals)


def mtl_material(fields: Mapping[str, Any]) -> dict[str, Any]:
    """One MTL material (a :func:`parse_mtl` entry) as a scene-v1 material dict.

    The choices:

    - ``color = Kd`` and ``kd = 1``: scene-v1's diffuse term is kd·color·(N·L), so the diffuse
      reflectance is exactly MTL's Kd (no Kd: white). Colours are clipped at 0.
    - ``ka = 0.1`` (scene-v1's default; the scene's ``ambient`` sets the level): ``Ka`` is
      ignored, because exporters write it inconsistently (Blender writes ``Ka 1 1 1``, which
      would make every object glow at full brightness under a white ambient).
    - ``ks = mean(Ks)`` (scene-v1's highlight weight is a scalar, white), ``shininess = Ns``
      (no Ns: 32, scene-v1's default), except illum 0 and 1 (no highlight): ``ks = 0``.
    - ``kr = mean(Ks)`` for the illum models with reflection: 3, 4, 5, 6, 7, 8, 9 (Fresnel, in 5
      and 7, is not modelled: the weight is constant; "ray trace off", in 8 and 9, means a
      reflection map, which rayfarm replaces by tracing); 0, 1, 2 and 10 have ``kr = 0``.
    - ``kt = 1 − d`` (dissolve; ``d`` wins when both are given), else ``kt = Tr``, else 0,
      clipped to [0, 1], for every illum model: dissolve is see-through.
    - ``ior = Ni`` for the transparency models 4, 6, 7, 9 (glass, refraction) when kt > 0;
      otherwise 1 (a dissolved surface does not bend the ray).
    - No ``illum``: 2 if mean(Ks) > 0, else 1. Unknown models (10 and above, negative) map as 2.
      Not mapped: ``Ke``, ``Tf``, ``sharpness``, texture maps (``map_*``, ``bump``, ``refl``).
    """
    kd = fields.get("kd", (1.0, 1.0, 1.0))
    ks = max(_mean(fields.get("ks", (0.0, 0.0, 0.0))), 0.0)
    illum = fields.get("illum")
    if illum is None:
        illum = 2 if ks > 0.0 else 1
    if "d" in fields:
        kt = 1.0 - float(fields["d"])
    else:
        kt = float(fields.get("tr", 0.0))
    kt = min(max(kt, 0.0), 1.0)
    ni = float(fields.get("ni", 1.0))
    return {
        "color": [max(float(c), 0.0) for c in kd],
        "ka": 0.1,
        "kd": 1.0,
        "ks": 0.0 if illum in _NO_HIGHLIGHT else ks,
        "shininess": max(float(fields.get("ns", 32.0)), 0.0),
        "kr": ks if illum in _REFLECTING else 0.0,
        "kt": kt,
        "ior": ni if illum in _TRANSMITTING and kt > 0.0 and ni > 0.0 else 1.0,
    }


def _obj_text(path: Path, where: str) -> str:
    if not path.is_file():
        raise SceneError.at(where, f"mesh file not found: {path}")
    try:
        return path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise SceneError.at(where, f"cannot read mesh file {path}: {exc}") from exc


def _mtl_files(text: str, folder: Path) -> list[Path]:
    """The MTL files an OBJ's ``mtllib`` lines name that exist inside its folder, in order.

    A line may name several files (space-separated) or one whose name holds spaces; files
    outside the OBJ's folder (``../``, absolute paths) and missing files are skipped."""
    base = folder.resolve()
    found: list[Path] = []
    for m in _MTLLIB.finditer(text):
        rest = m.group(1).split("#", 1)[0].strip()
        names = [rest] if (base / rest).is_file() else rest.split()
        for name in names:
            p = (base / name).resolve()
            if p.is_file() and p.is_relative_to(base) and p not in found:
                found.append(p)
    return found


def _mtl_resolver(obj_path: Path, mtl: bytes) -> Any:
    """trimesh's file resolver, except that the MTL trimesh asks for (it reads the text after the
    first ``mtllib`` as one file name) is all the OBJ's MTL files, concatenated: trimesh then
    knows every material :func:`obj_materials` knows, from any ``mtllib`` line or file."""
    import trimesh

    class MtlResolver(trimesh.resolvers.FilePathResolver):
        def get(self, name: str) -> bytes:
            if any(token.endswith(".mtl") for token in str(name).lower().split()):
                return mtl
            return super().get(name)

    return MtlResolver(str(obj_path))


def _mtl_bytes(files: list[Path]) -> bytes:
    parts = []
    for f in files:
        try:
            parts.append(f.read_bytes())
        except OSError:
            continue
    return b"\n".join(parts)


def obj_materials(path: str | Path) -> dict[str, dict[str, Any]]:
    """The materials of an OBJ's MTL files (its ``mtllib`` lines) as scene-v1 material dicts.

    ``{MTL material name: scene-v1 material}``, mapped by :func:`mtl_material` (see it for the
    choices). MTL files are read relative to the OBJ; missing ones, and any outside the OBJ's
    folder, are skipped; a name defined twice keeps its last definition. An OBJ without
    ``mtllib`` gives ``{}``.
    """
    path = Path(path)
    text = _obj_text(path, "mesh")
    out: dict[str, dict[str, Any]] = {}
    for mtl in _mtl_files(text, path.parent):
        try:
            mtl_text = mtl.read_text(encoding="utf-8", errors="replace")
        except OSError:
            continue
        for name, fields in parse_mtl(mtl_text).items():
            out[name] = mtl_material(fields)
    return out


def _first_use_order(text: str, known: Mapping[str, Any], default: str) -> list[str]:
    """Material names in the order the OBJ first uses them (unknown names → default)."""
    order: list[str] = []
    uses = list(_USEMTL.finditer(text))
    if not uses or _FACE.search(text, 0, uses[0].start()):
        order.append(default)  # faces before any usemtl
    for m in uses:
        name = m.group(1).split("#", 1)[0].strip()
        name = name if name in known else default
        if name not in order:
            order.append(name)
    return order


def load_obj_with_materials(
    path: str | Path,
    transform: MeshTransform | Mapping[str, Any] | None = None,
    smooth: bool = True,
    *,
    default_material: str = DEFAULT_MATERIAL,
    loc: str | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray]:
    """An OBJ as (vertices, faces, vertex normals or None, face material names).

    The first three are as :func:`load_mesh` gives them (the same smoothing over the whole mesh,
    so normals are continuous across material borders, and the same transform); the fourth is a
    ``(faces,)`` str array: the MTL material name of each face, or ``default_material`` for faces
    with no ``usemtl`` or with one naming a material no MTL file defines.

    Faces come grouped by material (trimesh's ``group_material``), the groups in the order the
    file first uses each material, each group's faces in file order; polygons are triangulated
    by trimesh (which is handed all the MTL files :func:`obj_materials` reads).
    """
    path = Path(path)
    where = f"{loc}.path" if loc else "mesh"
    text = _obj_text(path, where)
    known = obj_materials(path)
    import trimesh

    resolver = _mtl_resolver(path, _mtl_bytes(_mtl_files(text, path.parent)))
    try:
        loaded = trimesh.load(
            str(path), force="scene", process=False, group_material=True, resolver=resolver
        )
        parts = loaded.dump() if isinstance(loaded, trimesh.Scene) else [loaded]
    except Exception as exc:  # trimesh raises many kinds of errors for bad files
        raise SceneError.at(where, f"cannot read mesh file {path}: {exc}") from exc
    groups: dict[str, list[Any]] = {}
    for part in parts:
        if not isinstance(part, trimesh.Trimesh) or len(part.faces) == 0:
            continue
        material = getattr(getattr(part, "visual", None), "material", None)
        name = getattr(material, "name", None)
        groups.setdefault(name if name in known else default_material, []).append(part)
    if not groups:
        raise SceneError.at(where, f"mesh file {path} contains no triangles")
    order = _first_use_order(text, known, default_material)
    names = sorted(groups, key=lambda n: order.index(n) if n in order else len(order))
    vs, fs, counts, base = [], [], [], 0
    for name in names:
        count = 0
        for part in groups[name]:
            v = np.asarray(part.vertices, dtype=np.float64).reshape(-1, 3)
            f = np.asarray(part.faces, dtype=np.int64).reshape(-1, 3)
            vs.append(v)
            fs.append(f + base)
            base += len(v)
            count += len(f)
        counts.append(count)
    v, f, normals = _finish(np.concatenate(vs), np.concatenate(fs), path, where, transform, smooth)
    face_names = np.repeat(np.array(names, dtype=str), counts)
    return v, f, normals, face_names


def obj_to_objects(
    path: str | Path,
    transform: MeshTransform | Mapping[str, Any] | None = None,
    smooth: bool = True,
    *,
    prefix: str = "",
    default_material: str = DEFAULT_MATERIAL,
) -> tuple[list[dict[str, Any]], dict[str, dict[str, Any]]]:
    """A (multi-material) OBJ as scene-v1 ``triangles`` objects and their materials.

    scene-v1 gives every object one material, so the OBJ becomes one inline ``triangles`` object
    per material (in the order of :func:`load_obj_with_materials`), each with only the vertices
    its faces use and, with ``smooth``, the per-vertex normals computed over the whole mesh (no
    seams at material borders). The materials are :func:`obj_materials`' mapping; the default
    material (faces without a known one) is ``{}``, i.e. scene-v1's defaults. Every name gets
    ``prefix`` so that several OBJs can share a scene. Add both to a scene document::

        objects, materials = obj_to_objects("model.obj", prefix="model.")
        doc["objects"] += objects
        doc["materials"].update(materials)

    Inline triangles are validated face by face, so for meshes of 10^5 faces and more prefer a
    ``mesh`` object (one material for the whole file) or one OBJ file per material.
    """
    v, f, n, names = load_obj_with_materials(
        path, transform, smooth, default_material=default_material
    )
    mapped = obj_materials(path)
    _, first = np.unique(names, return_index=True)
    objects: list[dict[str, Any]] = []
    materials: dict[str, dict[str, Any]] = {}
    for start in np.sort(first):
        name = str(names[start])
        faces = f[names == name]
        used, inverse = np.unique(faces, return_inverse=True)
        obj: dict[str, Any] = {
            "type": "triangles",
            "vertices": v[used].tolist(),
            "faces": inverse.reshape(-1, 3).tolist(),
            "material": prefix + name,
        }
        if n is not None:
            normals = n[used].copy()
            # a vertex touching only zero-area faces has no normal; those faces are never hit
            normals[~np.any(normals != 0.0, axis=1)] = (0.0, 0.0, 1.0)
            obj["normals"] = normals.tolist()
        objects.append(obj)
        materials[prefix + name] = dict(mapped.get(name, {}))
    return objects, materials
