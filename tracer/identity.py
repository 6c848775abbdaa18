"""A scene's identity: its canonical form, the mesh files it reads, and its hash.

Two documents that mean the same scene (key order, spacing, defaults written out or left out)
have the same canonical form; the hash adds every mesh file's bytes, so it names exactly what a
worker renders (the farm stores scenes and caches them under it).
"""

import hashlib
import json
from pathlib import Path

import numpy as np

from .object_table import CONE, KINDS, POLYGON, SPHERE, ObjectTable
from .scene import Mesh, Scene, SceneError

__all__ = ["canonical_json", "mesh_files", "scene_hash"]


# -- canonical form and hash -----------------------------------------------------------------------
_JSON = {"sort_keys": True, "separators": (",", ":"), "ensure_ascii": False, "allow_nan": False}


def canonical_json(scene: Scene) -> bytes:
    """The document with every default filled in, as sorted-key, whitespace-free UTF-8 JSON.

    The same bytes as ``json.dumps(scene.model_dump(mode="json"), sort_keys=True,
    separators=(",", ":"), ensure_ascii=False, allow_nan=False)`` (tests/tracer/test_identity.py
    compares the two); the objects the table holds as arrays are written from the arrays."""
    doc = scene.model_dump(mode="json", exclude={"objects"})
    doc["objects"] = None
    parts = []
    for key in sorted(doc):
        if key == "objects":
            parts.append('"objects":[' + _objects_json(scene.objects) + "]")
        else:
            parts.append(json.dumps({key: doc[key]}, **_JSON)[1:-1])
    return ("{" + ",".join(parts) + "}").encode("utf-8")


def _reprs(values: np.ndarray) -> np.ndarray:
    """float.__repr__ (what json.dumps writes) of every value, as an object array of the same
    shape; each distinct value (by its bits: -0.0 is not 0.0) is formatted once."""
    bits, inverse = np.unique(values.reshape(-1).view(np.int64), return_inverse=True)
    text = np.array(list(map(repr, bits.view(np.float64).tolist())) or [""], dtype=object)
    return text[inverse.reshape(-1)].reshape(values.shape)


def _rows(consts: list[str], cols: np.ndarray) -> list[str]:
    """Row i: consts[0] + cols[i, 0] + consts[1] + ... + consts[-1] (cols: (k, len(consts) - 1)
    strings), one str.join per row."""
    out = np.empty((len(cols), 2 * cols.shape[1] + 1), dtype=object)
    out[:, 0::2] = np.array(consts, dtype=object)
    out[:, 1::2] = cols
    return list(map("".join, out.tolist()))


def _objects_json(table: ObjectTable) -> str:
    """table.dump(mode="json") as json.dumps writes the list's items (sorted keys), joined."""
    out = np.empty(len(table), dtype=object)
    names = np.array([json.dumps(n, ensure_ascii=False) for n in table.names] or [""], object)
    kinds = table.array_kind
    idx = np.flatnonzero(kinds == SPHERE)
    if len(idx):
        cols = _reprs(np.column_stack([table.sph_center, table.sph_radius]))
        cols = np.column_stack([cols[:, :3], names[table.material[idx]], cols[:, 3]])
        consts = ['{"center":[', ",", ",", '],"material":', ',"radius":', ',"type":"sphere"}']
        out[idx] = _rows(consts, cols)
    idx = np.flatnonzero(kinds == CONE)
    if len(idx):
        cols = _reprs(np.column_stack([table.cone_apex, table.cone_apex_radius, table.cone_base,
                                       table.cone_base_radius]))  # fmt: skip
        cols = np.column_stack([cols, names[table.material[idx]]])
        consts = ['{"apex":[', ",", ",", '],"apex_radius":', ',"base":[', ",", ",",
                  '],"base_radius":', ',"material":', ',"type":"cone"}']  # fmt: skip
        out[idx] = _rows(consts, cols)
    idx = np.flatnonzero(kinds == POLYGON)
    if len(idx):
        counts = np.diff(table.poly_start)
        mats = names[table.material[idx]]
        for m in np.unique(counts).tolist():  # the polygons of m vertices
            rows = np.flatnonzero(counts == m)
            pts = table.poly_vertices[table.poly_start[rows][:, None] + np.arange(m)]
            cols = np.column_stack([mats[rows], _reprs(pts.reshape(len(rows), 3 * m))])
            consts = ['{"material":', ',"type":"polygon","vertices":[[', *(
                [",", ",", "],["] * m)[:-1], "]]}"]  # fmt: skip
            out[idx[rows]] = _rows(consts, cols)
    for i, model in table.models.items():
        out[i] = json.dumps(model.model_dump(mode="json"), **_JSON)
    return ",".join(out.tolist())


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
    for i in np.flatnonzero(scene.objects.kind == KINDS.index("mesh")).tolist():
        obj = scene.objects[i]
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
