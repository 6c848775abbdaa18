"""The lecture's performance slide made real: a deterministic scene-v1 benchmark workload.

"1280x1024 image with 10 rays/pixel, 1000 objects": 600 spheres and 400 triangles over a checker
floor plane, mirror and Phong materials, two point lights, recursion depth 3.
The same seed always gives the same document, so rayfarm and POV-Ray render the same scene.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

SEED = 20240601
N_SPHERES = 600
N_TRIANGLES = 400

EYE = np.array([0.0, 3.4, 13.0])
LOOK_AT = np.array([0.0, 0.6, -4.0])
FOV_Y_DEG = 45.0

# Spheres and triangles live in this wedge of the floor: depth along -z, widening with depth.
Z_NEAR, Z_FAR = 6.0, -26.0

PHONG = {
    "phong_red": [0.80, 0.18, 0.14],
    "phong_orange": [0.92, 0.52, 0.12],
    "phong_yellow": [0.90, 0.80, 0.25],
    "phong_green": [0.22, 0.62, 0.28],
    "phong_teal": [0.12, 0.55, 0.60],
    "phong_blue": [0.18, 0.30, 0.80],
    "phong_violet": [0.50, 0.25, 0.70],
    "phong_ivory": [0.90, 0.88, 0.80],
}
MIRRORS = {"chrome": 0.8, "steel": 0.65, "smoke": 0.5}


def _materials(rng: np.random.Generator) -> dict[str, dict[str, Any]]:
    """Floor, Phong and mirror materials (shininess and kr drawn once from the seeded RNG)."""
    mats: dict[str, dict[str, Any]] = {
        "floor": {
            "color": [0.85, 0.84, 0.80],
            "ka": 0.1,
            "kd": 0.7,
            "checker": {"color": [0.12, 0.12, 0.15], "size": 1.0},
        }
    }
    for name, color in PHONG.items():
        mats[name] = {
            "color": color,
            "ka": 0.1,
            "kd": 0.7,
            "ks": 0.3,
            "shininess": int(rng.integers(40, 101)),
        }
    for name, kr in MIRRORS.items():
        mats[name] = {
            "color": [0.25, 0.25, 0.27],
            "ka": 0.1,
            "kd": 0.15,
            "ks": 0.6,
            "shininess": 100,
            "kr": kr,
        }
    return mats


def _half_width(z: float) -> float:
    """Half-width of the scatter region at depth z: a little wider than the camera's view."""
    return 2.5 + 0.55 * (Z_NEAR - z)


def _spheres(rng: np.random.Generator, names: list[str]) -> list[dict[str, Any]]:
    """600 non-overlapping spheres resting on (70 %) or floating above (30 %) the floor."""
    placed: list[tuple[np.ndarray, float]] = []
    # A few big mirror balls first, so the small ones fill in around them.
    hero = [([-3.2, 1.6, -3.0], 1.6), ([3.6, 1.3, -6.5], 1.3), ([0.4, 1.1, 1.2], 1.1)]
    for c, r in hero:
        placed.append((np.array(c), r))
    while len(placed) < N_SPHERES:
        r = float(np.exp(rng.uniform(math.log(0.12), math.log(0.7))))
        z = float(rng.uniform(Z_FAR, Z_NEAR))
        x = float(rng.uniform(-1.0, 1.0) * _half_width(z))
        floating = rng.random() < 0.3
        y = r + (float(rng.uniform(0.4, 3.0)) if floating else 0.0)
        c = np.array([x, y, z])
        if all(np.linalg.norm(c - c2) > r + r2 + 0.02 for c2, r2 in placed):
            placed.append((c, r))
    mirror_names = list(MIRRORS)
    objects = []
    for i, (c, r) in enumerate(placed):
        if i < len(hero):
            mat = mirror_names[i % len(mirror_names)]
        else:
            # Roughly one sphere in five is a mirror.
            mat = mirror_names[int(rng.integers(len(mirror_names)))] if rng.random() < 0.2 else None
            mat = mat or names[int(rng.integers(len(names)))]
        objects.append(
            {
                "type": "sphere",
                "center": [round(float(v), 5) for v in c],
                "radius": round(r, 5),
                "material": mat,
            }
        )
    return objects


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random 3x3 rotation matrix (QR of a Gaussian matrix, sign-fixed)."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def _triangles(
    rng: np.random.Generator, names: list[str], spheres: list[dict[str, Any]]
) -> list[dict[str, Any]]:
    """400 small tilted equilateral triangles floating like confetti, one object per colour."""
    centers = np.array([s["center"] for s in spheres])
    radii = np.array([s["radius"] for s in spheres])
    # The unit equilateral triangle around its centroid, in its own plane z = 0.
    unit = np.array([[math.cos(a), math.sin(a), 0.0] for a in (0.0, 2.094395102, 4.188790205)])
    by_mat: dict[str, tuple[list[list[float]], list[list[int]]]] = {}
    count = 0
    while count < N_TRIANGLES:
        size = float(rng.uniform(0.2, 0.45))  # circumradius
        z = float(rng.uniform(Z_FAR, Z_NEAR))
        x = float(rng.uniform(-1.0, 1.0) * _half_width(z))
        c = np.array([x, float(rng.uniform(0.5, 3.5)), z])
        if np.any(np.linalg.norm(centers - c, axis=1) < radii + size + 0.05):
            continue
        verts = c + (unit * size) @ _random_rotation(rng).T
        mat = names[int(rng.integers(len(names)))]
        vs, fs = by_mat.setdefault(mat, ([], []))
        base = len(vs)
        vs.extend([round(float(v), 5) for v in p] for p in verts)
        fs.append([base, base + 1, base + 2])
        count += 1
    return [
        {"type": "triangles", "vertices": vs, "faces": fs, "material": mat}
        for mat, (vs, fs) in sorted(by_mat.items())
    ]


def seeds_scene(width: int = 1280, height: int = 1024, spp: int = 10) -> dict[str, Any]:
    """The benchmark scene as a scene-v1 document (a JSON-ready dict); the same for every call."""
    rng = np.random.default_rng(SEED)
    mats = _materials(rng)
    phong_names = list(PHONG)
    spheres = _spheres(rng, phong_names)
    triangles = _triangles(rng, phong_names, spheres)
    assert sum(len(t["faces"]) for t in triangles) == N_TRIANGLES
    return {
        "format": "rayfarm/scene@1",
        "camera": {
            "eye": EYE.tolist(),
            "look_at": LOOK_AT.tolist(),
            "up": [0.0, 1.0, 0.0],
            "fov_y_deg": FOV_Y_DEG,
        },
        "image": {"width": width, "height": height, "spp": spp, "max_depth": 3, "seed": 0},
        "background": [0.32, 0.45, 0.68],
        "ambient": [1.0, 1.0, 1.0],
        "lights": [
            {"type": "point", "position": [-9.0, 14.0, 9.0], "color": [0.75, 0.72, 0.66]},
            {"type": "point", "position": [11.0, 9.0, 1.0], "color": [0.38, 0.42, 0.52]},
        ],
        "materials": mats,
        "objects": [
            {
                "type": "plane",
                "point": [0.0, 0.0, 0.0],
                "normal": [0.0, 1.0, 0.0],
                "material": "floor",
            },
            *spheres,
            *triangles,
        ],
    }


def write_scene(path: str | Path, **kw: Any) -> Path:
    """Write seeds_scene(**kw) as JSON to path and return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(seeds_scene(**kw), indent=1) + "\n")
    return path


if __name__ == "__main__":
    import sys

    print(write_scene(sys.argv[1] if len(sys.argv) > 1 else "bench/results/seeds.scene.json"))
