"""NFF ⇄ scene-v1: :func:`nff_to_scene`, :func:`scene_to_nff` and :func:`convert_file`.

NFF → scene-v1 follows docs/scene-format.md, "NFF files" (see :mod:`tracer.loaders.nff`). scene-v1
→ NFF is the inverse of that mapping for what NFF can express: camera, resolution, background,
point lights (colours written unless every light has the 1/sqrt(N) an uncoloured NFF light gets),
materials as ``f`` lines (ka = 0.1, kr = ks or no highlight, ior only for kt > 0, no checker),
spheres, cones, polygons, triangles with normals as ``pp 3`` and triangles without as ``p 3``.
Planes, meshes, the other material values, a non-white ambient and spp/max_depth/seed other than
1/5/0 raise a :class:`SceneError` naming the field, or with ``lossy=True`` are skipped (or
approximated) with a warning each. Material names and unused materials are not kept (NFF has none):
reading the NFF back names the materials ``m0, m1, ...`` in order of first use.

For the SPD files, NFF → scene → NFF → scene gives the same document.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..loading import load_scene
from ..scene import Scene, SceneError
from .nff import NFF_KA, NO_HIGHLIGHT, parse_nff, parse_nff_located

__all__ = ["FORMATS", "convert_file", "dump_json", "nff_to_scene", "scene_to_nff"]

FORMATS = {".nff": "nff", ".json": "json", ".yaml": "yaml", ".yml": "yaml"}
HITHER = 0.001  # NFF requires one; rayfarm ignores it


def nff_to_scene(text: str, name: str = "<nff>") -> dict:
    """An NFF file's text → a scene-v1 document (the same as :func:`parse_nff`)."""
    return parse_nff(text, name)


def _num(x: float) -> str:
    """The shortest text that reads back as the same float ('12' for 12.0)."""
    s = repr(float(x))
    return s[:-2] if s.endswith(".0") else s


def _nums(values) -> str:
    return " ".join(map(_num, values))


def _f_line(name: str, m, problems: list[tuple[str, str]]) -> str:
    """The ``f`` line of a material, recording what NFF cannot keep (approximated in lossy)."""
    loc = f"materials.{name}"
    if m.checker is not None:
        problems.append((f"{loc}.checker", "NFF has no checker texture (the checker is dropped)"))
    if tuple(m.emission) != (0.0, 0.0, 0.0):
        problems.append((f"{loc}.emission", "NFF has no emission (the emission is dropped)"))
    if m.ka != NFF_KA:
        problems.append((f"{loc}.ka", f"NFF's ka is always {NFF_KA:g}, got {m.ka:g}"))
    ks, kr, shine = m.ks, m.kr, m.shininess
    if ks == kr:
        nff_ks = ks
        if ks > 0 and shine >= NO_HIGHLIGHT:
            problems.append(
                (
                    f"{loc}.shininess",
                    f"NFF reads a shininess >= {NO_HIGHLIGHT:g} as 'no highlight', but ks = {ks:g}",
                )
            )
    elif ks == 0 and shine >= NO_HIGHLIGHT:
        nff_ks = kr  # a mirror without highlight: NFF's Ks with Shine >= 100000
    elif ks == 0:
        nff_ks, shine = kr, NO_HIGHLIGHT
        problems.append(
            (
                f"{loc}.kr",
                f"NFF's Ks is both the highlight (ks) and the mirror (kr) weight: a mirror "
                f"without highlight needs shininess >= {NO_HIGHLIGHT:g}, got {m.shininess:g} "
                f"(kr = {kr:g}, ks = 0)",
            )
        )
    else:
        nff_ks = kr
        problems.append(
            (
                f"{loc}.kr",
                f"NFF's Ks is both the highlight (ks) and the mirror (kr) weight: they must be "
                f"equal, got ks = {ks:g}, kr = {kr:g} (Ks = kr is written)",
            )
        )
    ior = m.ior
    if m.kt == 0 and ior != 1:
        problems.append(
            (f"{loc}.ior", f"NFF keeps ior only for transparent materials (kt > 0), got {ior:g}")
        )
        ior = 1.0
    values = (*m.color, m.kd, nff_ks, shine, m.kt, ior if m.kt > 0 else 1.0)
    return "f " + _nums(values)


def _triangles(scene: Scene, index: int, problems: list[tuple[str, str]]) -> list[str]:
    """``pp 3`` (with normals) or ``p 3`` lines for a triangles object."""
    obj = scene.objects[index]
    v = np.asarray(obj.vertices, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(obj.faces, dtype=np.int64).reshape(-1, 3)
    out: list[str] = []
    if obj.normals is not None:  # written as given (not normalised): the document round-trips
        vn = np.asarray(obj.normals, dtype=np.float64).reshape(-1, 3)
        rows = [_nums(r) for r in np.concatenate([v, vn], axis=1).tolist()]
        for a, b, c in f.tolist():
            out += ["pp 3", rows[a], rows[b], rows[c]]
        return out
    corners = v[f]
    area = np.linalg.norm(
        np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1
    )
    size = np.abs(v).max() if len(v) else 0.0
    bad = np.flatnonzero(area <= 1e-24 * max(size * size, 1e-300))
    for j in bad[:3].tolist():
        problems.append(
            (
                f"objects.{index}.faces.{j}",
                "zero-area triangle: as NFF's 'p 3' it would be an invalid polygon (skipped)",
            )
        )
    if len(bad) > 3:
        problems.append((f"objects.{index}.faces", f"... and {len(bad) - 3} more"))
    rows = [_nums(r) for r in v.tolist()]
    keep = np.ones(len(f), dtype=bool)
    keep[bad] = False
    for a, b, c in f[keep].tolist():
        out += ["p 3", rows[a], rows[b], rows[c]]
    return out


def scene_to_nff(
    scene: Scene | Mapping[str, Any] | str | bytes,
    *,
    lossy: bool = False,
    warnings: list[str] | None = None,
) -> str:
    """A scene (a :class:`Scene` or anything ``load_scene`` reads) → NFF text.

    Raises :class:`SceneError` listing everything NFF cannot express; with ``lossy=True`` it skips
    or approximates those instead and appends one message per item to ``warnings`` (if given).
    """
    sc = scene if isinstance(scene, Scene) else load_scene(scene)
    problems: list[tuple[str, str]] = []
    img = sc.image
    for field, default, what in (
        ("spp", 1, "samples per pixel"),
        ("max_depth", 5, "recursion depth (a reader uses 5)"),
        ("seed", 0, "sampling seed"),
    ):
        value = getattr(img, field)
        if value != default:
            problems.append((f"image.{field}", f"NFF has no {what}; got {value} (not {default})"))
    if sc.radiosity is not None:
        problems.append(("radiosity", "NFF has no radiosity (Whitted only: it is dropped)"))
    if sc.caustics is not None:
        problems.append(("caustics", "NFF has no caustics (Whitted only: they are dropped)"))
    if tuple(sc.ambient) != (1.0, 1.0, 1.0):
        problems.append(("ambient", f"NFF's ambient is white, got {list(sc.ambient)}"))

    cam = sc.camera
    lines = [
        "# NFF written by rayfarm from a scene-v1 document",
        "b " + _nums(sc.background),
        "v",
        "from " + _nums(cam.eye),
        "at " + _nums(cam.look_at),
        "up " + _nums(cam.up),
        "angle " + _num(cam.fov_y_deg),
        "hither " + _num(HITHER),
        f"resolution {img.width} {img.height}",
    ]
    count = len(sc.lights)
    plain = (1.0 / math.sqrt(count),) * 3 if count else ()
    coloured = any(tuple(lt.color) != plain for lt in sc.lights)
    for lt in sc.lights:
        lines.append("l " + _nums(lt.position) + (" " + _nums(lt.color) if coloured else ""))

    f_lines: dict[str, str] = {}
    current = None
    for i, obj in enumerate(sc.objects):
        if obj.type in ("plane", "mesh"):
            what = "infinite planes" if obj.type == "plane" else "mesh files"
            problems.append((f"objects.{i}", f"NFF has no {what} (the {obj.type} is skipped)"))
            continue
        if obj.material not in f_lines:
            f_lines[obj.material] = _f_line(obj.material, sc.materials[obj.material], problems)
        if obj.material != current:
            lines.append(f_lines[obj.material])
            current = obj.material
        if obj.type == "sphere":
            lines.append(f"s {_nums(obj.center)} {_num(obj.radius)}")
        elif obj.type == "cone":
            lines.append(
                f"c {_nums(obj.base)} {_num(obj.base_radius)} "
                f"{_nums(obj.apex)} {_num(obj.apex_radius)}"
            )
        elif obj.type == "polygon":
            lines.append(f"p {len(obj.vertices)}")
            lines += [_nums(p) for p in obj.vertices]
        else:  # triangles
            lines += _triangles(sc, i, problems)

    if problems and not lossy:
        raise SceneError(
            [{"loc": loc, "msg": f"cannot be written as NFF: {msg}"} for loc, msg in problems]
        )
    if warnings is not None:
        warnings += [f"{loc}: {msg}" for loc, msg in problems]
    return "\n".join(lines) + "\n"


def dump_json(doc: Mapping[str, Any]) -> str:
    """A scene document as JSON, one light, material or object per line."""

    def enc(value: Any) -> str:
        return json.dumps(value, allow_nan=False, ensure_ascii=False)

    parts = []
    for key, value in doc.items():
        if key in ("lights", "objects") and value:
            inner = ",\n".join("    " + enc(v) for v in value)
            parts.append(f"  {enc(key)}: [\n{inner}\n  ]")
        elif key == "materials" and value:
            inner = ",\n".join(f"    {enc(k)}: {enc(v)}" for k, v in value.items())
            parts.append(f"  {enc(key)}: {{\n{inner}\n  }}")
        else:
            parts.append(f"  {enc(key)}: {enc(value)}")
    return "{\n" + ",\n".join(parts) + "\n}\n"


def _format(path: Path, role: str) -> str:
    kind = FORMATS.get(path.suffix.lower())
    if kind is None:
        raise SceneError.at(str(path), f"{role} must end in {', '.join(FORMATS)}")
    return kind


def read_any(path: str | Path) -> tuple[Scene, dict | None]:
    """A scene file → (validated Scene, the NFF document as parsed, or None for JSON/YAML)."""
    path = Path(path)
    if _format(path, "the input") != "nff":
        return load_scene(path), None
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except FileNotFoundError:
        raise SceneError.at(str(path), "scene file not found") from None
    except OSError as exc:
        raise SceneError.at(
            str(path), f"cannot read the scene file: {exc.strerror or exc}"
        ) from None
    except UnicodeDecodeError as exc:
        raise SceneError.at(str(path), f"not UTF-8 text (bad byte at offset {exc.start})") from None
    doc, relocate = parse_nff_located(text, str(path))
    try:
        scene = load_scene(doc, base_dir=path.absolute().parent)
    except SceneError as err:
        raise SceneError(relocate(err.errors)) from None
    objects = doc["objects"]  # the NFF reader's columns, as the document's list
    objects = objects.to_dicts() if hasattr(objects, "to_dicts") else objects
    return scene, {**doc, "objects": objects}


def convert_file(
    src: str | Path, dst: str | Path, *, lossy: bool = False
) -> tuple[Scene, list[str]]:
    """Convert a scene file; formats by suffix (.nff, .json, .yaml, .yml).

    Returns the scene and the warnings (what ``lossy`` skipped). Raises SceneError for an invalid
    input or, without ``lossy``, for what the output format cannot express; OSError on write.
    """
    src, dst = Path(src), Path(dst)
    out_kind = _format(dst, "the output")
    scene, doc = read_any(src)
    warnings: list[str] = []
    if out_kind == "nff":
        text = scene_to_nff(scene, lossy=lossy, warnings=warnings)
    else:
        if doc is None:
            doc = scene.model_dump(mode="json", exclude_none=True)
            if any(o.type == "mesh" for o in scene.objects) and (
                src.absolute().parent != dst.absolute().parent
            ):
                warnings.append(
                    f"mesh paths stay relative to {src.absolute().parent}, not the output's folder"
                )
        if out_kind == "json":
            text = dump_json(doc)
        else:
            import yaml

            text = yaml.safe_dump(dict(doc), sort_keys=False, default_flow_style=None, width=100)
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_text(text, encoding="utf-8")
    return scene, warnings
