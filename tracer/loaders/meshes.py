"""Triangle arrays for ``mesh`` (a file, via trimesh) and ``triangles`` (inline) scene objects.

Both return ``(vertices float64 (n, 3), faces int32 (m, 3), vertex normals float64 (n, 3) | None)``.
Mesh files are transformed as scene-v1 says: scale, then rotate X, Y, Z (degrees, about the world
axes), then translate, i.e. ``v' = Rz @ Ry @ Rx @ (S v) + t``; normals use the inverse transpose.
"""

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from ..scene import Mesh, MeshTransform, Scene, SceneError, Triangles

__all__ = ["load_mesh", "object_arrays", "transform_matrix", "triangles_arrays"]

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


def _read(path: Path, where: str) -> trimesh.Trimesh:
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
    v = np.asarray(mesh.vertices, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3)
    if not np.isfinite(v).all():
        raise SceneError.at(where, f"mesh file {path} has non-finite vertex coordinates")
    if f.min() < 0 or f.max() >= len(v):
        raise SceneError.at(where, f"mesh file {path} has face indices out of range")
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
