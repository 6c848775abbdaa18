"""POV-Ray 3.7 as the peer renderer: scene-v1 to SDL, running povray, parsing its statistics.

What the translation matches (checked against a numpy scene-v1 reference at one ray per pixel:
mean difference 0.001, differences only on edges and in aliased reflections):
- camera rays: the same eye, basis and image-plane size, given as explicit vectors;
- sphere, plane and triangle geometry; the checker parity (POV's checker is
  floor(x)+floor(y)+floor(z) mod 2 in pattern space, scaled by the cell size);
- ambient: POV multiplies the finish's ambient by the pigment colour and by global ambient_light,
  so `ambient ka` gives ka*C*ambient (writing `ambient ka*C` would count C twice);
- Lambert diffuse; the Phong highlight (POV's `phong` is ks*(R.V)^phong_size times the light
  colour, not tinted by the pigment, as in scene-v1);
- reflection: `reflection kr` adds kr*reflected, with no energy conservation and no Fresnel;
- point lights with no fall-off, hard shadows, background;
- recursion depth: max_trace_level = max_depth + 1, as POV counts the camera ray as level 1;
  adc_bailout 0 so that no ray is cut for its low weight.

What cannot match exactly:
- Sampling: POV's +AM1 antialiasing traces one ray per pixel, then R*R jittered rays in every
  pixel whose colour differs from a neighbour's by more than the threshold (+A0.0: nearly all),
  so +A0.0 +AM1 +R3 is ~10 rays per pixel, but the samples are POV's, not scene-v1's stratified.
- Transparency (kt, ior): POV's `transmit` also scales down the local lighting by (1 - kt), and its
  transparent objects let light through in shadow tests; scene-v1 does neither. Approximate.
- Highlights and diffuse where N.L < 0 on a surface seen from behind follow POV's own rules.
- POV runs its own bounding hierarchy and a shadow cache, so its ray-object test counts are its own.
- `mesh` objects (external files) are not translated.
"""

from __future__ import annotations

import math
import re
import shutil
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
from measure import run_measured

MATERIAL_DEFAULTS: dict[str, Any] = {
    "color": [1.0, 1.0, 1.0],
    "ka": 0.1,
    "kd": 0.9,
    "ks": 0.0,
    "shininess": 32.0,
    "kr": 0.0,
    "kt": 0.0,
    "ior": 1.0,
    "checker": None,
}


def _f(x: float) -> str:
    """A number as POV reads it: short, exact enough, never in a locale's format."""
    return f"{float(x) + 0.0:.9g}"  # + 0.0 turns -0.0 into 0


def _v(v: Any) -> str:
    """A 3-vector as `<x, y, z>`."""
    return "<" + ", ".join(_f(x) for x in v) + ">"


def _camera(doc: dict[str, Any]) -> str:
    """The scene-v1 camera as an explicit POV perspective camera.

    POV's perspective ray for image coordinates (x, y) in [-0.5, 0.5] is
    direction + x*right + y*up, so direction = -n, right = 2W*u, up = 2H*v reproduces scene-v1's
    ray formula term by term, with no handedness flip and no mirror image. The equivalent look_at
    form (it renders the identical image) is
    `location eye look_at at sky up right -x*w/h up y angle 2*atan(tan(fov_y/2)*w/h)` (degrees).
    """
    cam, img = doc["camera"], doc["image"]
    eye = np.asarray(cam["eye"], float)
    n = eye - np.asarray(cam["look_at"], float)
    n /= np.linalg.norm(n)
    u = np.cross(np.asarray(cam.get("up", [0, 1, 0]), float), n)
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    h = math.tan(math.radians(cam["fov_y_deg"]) / 2)
    w = h * img["width"] / img["height"]
    angle = math.degrees(2 * math.atan(w))
    return (
        f"// horizontal angle {angle:.6f} deg for fov_y {_f(cam['fov_y_deg'])} deg\n"
        "camera {\n  perspective\n"
        f"  location {_v(eye)}\n  direction {_v(-n)}\n"
        f"  right {_v(2 * w * u)}\n  up {_v(2 * h * v)}\n}}\n"
    )


def _texture(name: str, mat: dict[str, Any]) -> str:
    """One material as a declared POV texture."""
    m = {**MATERIAL_DEFAULTS, **mat}
    kt = float(m["kt"])
    col = (
        "rgb " + _v(m["color"]) if kt == 0 else f"rgbt <{', '.join(map(_f, m['color']))}, {_f(kt)}>"
    )
    if m["checker"]:
        ch = m["checker"]
        pigment = f"checker {col}, rgb {_v(ch['color'])} scale {_f(ch.get('size', 1.0))}"
    else:
        pigment = col
    finish = f"ambient {_f(m['ka'])} diffuse {_f(m['kd'])}"
    if m["ks"] > 0:
        finish += f" phong {_f(m['ks'])} phong_size {_f(m['shininess'])}"
    if m["kr"] > 0:
        finish += f" reflection {_f(m['kr'])}"
    return (
        f"#declare M_{name} = texture {{\n  pigment {{ {pigment} }}\n  finish {{ {finish} }}\n}}\n"
    )


def _interior(doc: dict[str, Any], mat_name: str) -> str:
    """` interior { ior n }` for transparent materials, else empty."""
    m = {**MATERIAL_DEFAULTS, **doc["materials"][mat_name]}
    return f" interior {{ ior {_f(m['ior'])} }}" if m["kt"] > 0 else ""


def _mesh2(obj: dict[str, Any]) -> str:
    """A `triangles` object as a POV mesh2 (smooth when it has per-vertex normals)."""
    verts = obj["vertices"]
    lines = [f"mesh2 {{\n  vertex_vectors {{ {len(verts)},"]
    lines += [f"    {_v(p)}," for p in verts]
    lines[-1] = lines[-1].rstrip(",")
    lines.append("  }")
    if obj.get("normals"):
        lines.append(f"  normal_vectors {{ {len(obj['normals'])},")
        lines += [f"    {_v(p)}," for p in obj["normals"]]
        lines[-1] = lines[-1].rstrip(",")
        lines.append("  }")
    lines.append(f"  face_indices {{ {len(obj['faces'])},")
    lines += [f"    <{a}, {b}, {c}>," for a, b, c in obj["faces"]]
    lines[-1] = lines[-1].rstrip(",")
    lines.append("  }")
    return "\n".join(lines) + "\n"


def _shape(obj: dict[str, Any]) -> str:
    """The geometry of one scene-v1 object, without its texture or closing brace."""
    t = obj["type"]
    if t == "sphere":
        return f"sphere {{ {_v(obj['center'])}, {_f(obj['radius'])}"
    if t == "plane":
        nrm = np.asarray(obj["normal"], float)
        nrm /= np.linalg.norm(nrm)
        d = float(np.dot(nrm, obj["point"]))
        return f"plane {{ {_v(nrm)}, {_f(d)}"
    if t == "triangles":
        return _mesh2(obj)
    if t == "polygon":
        pts = [*obj["vertices"], obj["vertices"][0]]  # POV wants the loop closed
        return f"polygon {{ {len(pts)}, " + ", ".join(_v(p) for p in pts)
    if t == "cone":
        b, a = obj["base"], obj["apex"]
        rb, ra = obj["base_radius"], obj["apex_radius"]
        if rb == ra:
            return f"cylinder {{ {_v(b)}, {_v(a)}, {_f(rb)} open"
        return f"cone {{ {_v(b)}, {_f(rb)}, {_v(a)}, {_f(ra)} open"
    raise NotImplementedError(f"to_pov: object type {t!r} is not translated")


def to_pov(doc: dict[str, Any]) -> str:
    """A scene-v1 document as POV-Ray 3.7 SDL (see the module docstring for what matches)."""
    img = doc["image"]
    max_depth = int(img.get("max_depth", 5))
    out = [
        "// Generated from a rayfarm scene-v1 document by bench/povray.py\n#version 3.7;\n",
        "global_settings {\n  assumed_gamma 1.0\n"
        f"  max_trace_level {max_depth + 1}\n  adc_bailout 0\n"
        f"  ambient_light rgb {_v(doc.get('ambient', [1, 1, 1]))}\n}}\n",
        f"background {{ rgb {_v(doc.get('background', [0, 0, 0]))} }}\n",
        _camera(doc),
    ]
    for light in doc.get("lights", []):
        out.append(
            f"light_source {{ {_v(light['position'])} rgb {_v(light.get('color', [1] * 3))} }}\n"
        )
    out += [_texture(name, mat) for name, mat in doc["materials"].items()]
    for obj in doc["objects"]:
        mat = obj["material"]
        out.append(f"{_shape(obj)} texture {{ M_{mat} }}{_interior(doc, mat)} }}\n")
    return "".join(out)


def ensure_povray() -> str | None:
    """Path of `povray`; installs Debian's package with apt-get if missing; None on failure."""
    found = shutil.which("povray")
    if found or not shutil.which("apt-get"):
        return found
    try:
        subprocess.run(["apt-get", "update"], check=True, capture_output=True)
        subprocess.run(["apt-get", "install", "-y", "povray"], check=True, capture_output=True)
    except (OSError, subprocess.CalledProcessError):
        return None
    return shutil.which("povray")


def _num(s: str) -> int:
    return int(s.replace(",", ""))


def parse_stats(text: str) -> dict[str, Any]:
    """Ray counts and times from POV-Ray 3.7's end-of-render statistics (its console output).

    POV's "Rays" counts camera rays (Pixels + Samples) plus reflected and refracted ones but not
    shadow rays, so rays_total = Rays + Shadow Ray Tests.
    """
    patterns = {
        "pixels": r"Pixels:\s+([\d,]+)",
        "samples": r"Samples:\s+([\d,]+)",
        "rays": r"Rays:\s+([\d,]+)\s+Saved",
        "shadow_rays": r"Shadow Ray Tests:\s+([\d,]+)",
        "shadow_cache_hits": r"Shadow Cache Hits:\s+([\d,]+)",
        "reflected_rays": r"Reflected Rays:\s+([\d,]+)",
        "refracted_rays": r"Refracted Rays:\s+([\d,]+)",
        "transmitted_rays": r"Transmitted Rays:\s+([\d,]+)",
    }
    stats: dict[str, Any] = {}
    for key, pat in patterns.items():
        m = re.search(pat, text)
        stats[key] = _num(m.group(1)) if m else 0
    stats["camera_rays"] = stats["pixels"] + stats["samples"]
    stats["rays_total"] = stats["rays"] + stats["shadow_rays"]
    m = re.search(
        r"Trace Time:.*?\(([\d.]+) seconds\)\s*using (\d+) thread\(s\) with ([\d.]+)", text
    )
    if m:
        stats["trace_time_s"] = float(m.group(1))
        stats["threads"] = int(m.group(2))
        stats["trace_cpu_s"] = float(m.group(3))
    m = re.search(r"Parse Time:.*?\(([\d.]+) seconds\)", text)
    if m:
        stats["parse_time_s"] = float(m.group(1))
    return stats


def run_povray(
    pov_path: str | Path,
    out_png: str | Path,
    width: int,
    height: int,
    threads: int = 2,
    extra: tuple[str, ...] = ("+A0.0", "+AM1", "+R3"),
) -> dict[str, Any]:
    """Render pov_path with povray: wall time (s, perf_counter around the child), POV's ray counts
    and times from its statistics, peak memory (MiB) and the command line."""
    exe = shutil.which("povray") or "povray"
    cmd = [
        exe,
        f"+I{pov_path}",
        f"+O{out_png}",
        f"+W{width}",
        f"+H{height}",
        "-D",
        f"+WT{threads}",
        *extra,
    ]
    run = run_measured(cmd)
    if run.returncode != 0:
        raise RuntimeError(f"povray failed ({run.returncode}): {run.output[-2000:]}")
    # POV 3.7 prints all its streams, statistics included, to stderr; run.output holds both.
    return {
        "wall_s": run.wall_s,
        "command": cmd,
        "peak_rss_tree_mib": run.peak_rss_tree_mib,
        "maxrss_single_mib": run.maxrss_single_mib,
        **parse_stats(run.output),
    }
