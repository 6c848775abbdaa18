"""A scene's identity: its canonical form, the mesh files it reads, and its hash.

Two documents that mean the same scene (key order, spacing, defaults written out or left out)
have the same canonical form; the hash adds every mesh file's bytes, so it names exactly what a
worker renders (the farm stores scenes and caches them under it).
"""

import hashlib
import json
from pathlib import Path

from .scene import Mesh, Scene, SceneError

__all__ = ["canonical_json", "mesh_files", "scene_hash"]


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
