"""Small scene documents shared by the tests (plain dicts, scene-v1)."""

from __future__ import annotations

import copy


def feature_scene(width: int = 48, height: int = 36, max_depth: int = 5) -> dict:
    """Every analytic feature: checker plane, mirror and glass spheres, concave polygon, smooth
    triangles, a cone, two lights."""
    return {
        "format": "rayfarm/scene@1",
        "camera": {"eye": [0, 1.2, 6], "look_at": [0, 0.6, 0], "up": [0, 1, 0], "fov_y_deg": 45},
        "image": {"width": width, "height": height, "spp": 1, "max_depth": max_depth, "seed": 0},
        "background": [0.05, 0.05, 0.1],
        "ambient": [1, 1, 1],
        "lights": [
            {"type": "point", "position": [5, 8, 6], "color": [0.8, 0.8, 0.8]},
            {"type": "point", "position": [-4, 5, 2], "color": [0.3, 0.3, 0.4]},
        ],
        "materials": {
            "floor": {"color": [0.9, 0.9, 0.9], "ka": 0.1, "kd": 0.8,
                      "checker": {"color": [0.1, 0.1, 0.1], "size": 1.0}},
            "mirror": {"color": [0.1, 0.1, 0.1], "ka": 0.0, "kd": 0.1, "ks": 0.8,
                       "shininess": 200, "kr": 0.9},
            "glass": {"color": [1, 1, 1], "ka": 0.0, "kd": 0.0, "ks": 0.6, "shininess": 300,
                      "kr": 0.1, "kt": 0.9, "ior": 1.5},
            "red": {"color": [0.8, 0.2, 0.1], "kd": 0.7, "ks": 0.3, "shininess": 40},
        },
        "objects": [
            {"type": "plane", "point": [0, -0.001, 0], "normal": [0, 1, 0], "material": "floor"},
            {"type": "sphere", "center": [-1, 1, 0], "radius": 1, "material": "mirror"},
            {"type": "sphere", "center": [1.1, 0.6, 1.3], "radius": 0.6, "material": "glass"},
            {"type": "polygon", "material": "red",
             "vertices": [[1, 0, -1], [3, 0, -1], [3, 2, -1], [2, 1, -1], [1, 2, -1]]},
            {"type": "triangles", "material": "red",
             "vertices": [[-0.5, 0, 2], [0.5, 0, 2.2], [0, 0.9, 2.1]], "faces": [[0, 1, 2]],
             "normals": [[-0.3, 0.2, 1], [0.3, 0.2, 1], [0, 0.5, 1]]},
            {"type": "cone", "base": [-2.6, 0, 1.2], "base_radius": 0.4,
             "apex": [-2.6, 1.2, 1.2], "apex_radius": 0.1, "material": "red"},
        ],
    }  # fmt: skip


def transformed(doc: dict, scale: float = 1.0, shift=(0.0, 0.0, 0.0)) -> dict:
    """The same scene with every position scaled about the origin, then translated."""
    doc = copy.deepcopy(doc)

    def tp(p):
        return [x * scale + s for x, s in zip(p, shift, strict=True)]

    cam = doc["camera"]
    cam["eye"], cam["look_at"] = tp(cam["eye"]), tp(cam["look_at"])
    for light in doc["lights"]:
        light["position"] = tp(light["position"])
    for m in doc["materials"].values():
        if "checker" in m:  # the checker is a world-space pattern: scale its cells too
            m["checker"]["size"] *= scale
    for o in doc["objects"]:
        for key in ("center", "point", "base", "apex"):
            if key in o:
                o[key] = tp(o[key])
        for key in ("radius", "base_radius", "apex_radius"):
            if key in o:
                o[key] *= scale
        if "vertices" in o:
            o["vertices"] = [tp(v) for v in o["vertices"]]
    return doc


def one_scene(objects, materials, lights=None, camera=None, width=41, height=31, **image) -> dict:
    """A minimal scene-v1 document around the given objects (white ambient, one white light)."""
    return {
        "format": "rayfarm/scene@1",
        "camera": camera
        or {"eye": [0, 0, 5], "look_at": [0, 0, 0], "up": [0, 1, 0], "fov_y_deg": 40},
        "image": {"width": width, "height": height, **image},
        "background": [0.05, 0.05, 0.1],
        "ambient": [1, 1, 1],
        "lights": [{"type": "point", "position": [2, 3, 6]}] if lights is None else lights,
        "materials": materials,
        "objects": objects,
    }
