"""Small scene documents shared by the tests (plain dicts, scene-v1)."""

from __future__ import annotations

import contextlib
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


# -- huge beside small (issue 13): a 0.3-wide scene on a planet, inside a sky dome ---------------
Y0 = 0.1  # the floor's top: off the checker's y = 0 cell boundary


def small_objects(y0: float = Y0) -> list:
    """About 0.3 in size: a diffuse, a mirror and a glass sphere, a cone, an octahedron (a
    triangle mesh) and a concave polygon standing behind them, all on the floor y = y0."""
    o = [-0.05, y0 + 0.08, -0.28]
    s = 0.08
    octa = [
        [o[0] + s, o[1], o[2]],
        [o[0] - s, o[1], o[2]],
        [o[0], o[1] + s, o[2]],
        [o[0], o[1] - s, o[2]],
        [o[0], o[1], o[2] + s],
        [o[0], o[1], o[2] - s],
    ]
    faces = [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]]
    return [
        {"type": "sphere", "center": [-0.2, y0 + 0.12, 0], "radius": 0.12, "material": "red"},
        {"type": "sphere", "center": [0.15, y0 + 0.1, -0.12], "radius": 0.1, "material": "mirror"},
        {"type": "sphere", "center": [0.04, y0 + 0.06, 0.2], "radius": 0.06, "material": "glass"},
        {"type": "cone", "base": [0.32, y0, 0.12], "base_radius": 0.06,
         "apex": [0.32, y0 + 0.25, 0.12], "apex_radius": 0.02, "material": "red"},
        {"type": "triangles", "vertices": octa, "faces": faces, "material": "blue"},
        {"type": "polygon", "material": "blue",
         "vertices": [[-0.45, y0, -0.5], [0.45, y0, -0.5], [0.45, y0 + 0.32, -0.5],
                      [0.0, y0 + 0.16, -0.5], [-0.45, y0 + 0.32, -0.5]]},
    ]  # fmt: skip


EXTENT_MATERIALS = {
    "floor": {"color": [0.85, 0.85, 0.8], "ka": 0.1, "kd": 0.8,
              "checker": {"color": [0.2, 0.3, 0.25], "size": 0.125}},
    "sky": {"color": [0.5, 0.6, 0.9], "ka": 0.3, "kd": 0.6},
    "red": {"color": [0.8, 0.2, 0.1], "ka": 0.1, "kd": 0.7, "ks": 0.4, "shininess": 40},
    "blue": {"color": [0.2, 0.3, 0.8], "ka": 0.1, "kd": 0.7, "ks": 0.2, "shininess": 20},
    "mirror": {"color": [0.2, 0.2, 0.2], "ka": 0.05, "kd": 0.1, "ks": 0.6, "shininess": 100,
               "kr": 0.8},
    "glass": {"color": [1, 1, 1], "ka": 0.0, "kd": 0.0, "ks": 0.5, "shininess": 200, "kr": 0.1,
              "kt": 0.9, "ior": 1.5},
}  # fmt: skip


def extent_scene(case: str, radius: float = 1e3, width: int = 96, height: int = 72) -> dict:
    """The small scene (`small_objects`) on a floor, seen from 1.2 away, two lights:

    - "planet": the floor is a sphere of `radius` whose top touches y = Y0;
    - "dome": a plane floor, everything inside a matte sphere of `radius` (the sky);
    - "tiny": the planet scene scaled by 1e-4/0.3 (objects ~1e-4 across; `radius` not scaled);
    - "far": the planet scene with camera, lights and all moved by (3e6, 1e6, -2e6) (an even
      number of checker cells on every axis: the pattern maps onto itself)."""
    objs = small_objects()
    if case == "dome":
        objs = [{"type": "plane", "point": [0, Y0, 0], "normal": [0, 1, 0], "material": "floor"},
                {"type": "sphere", "center": [0, Y0, 0], "radius": radius, "material": "sky"},
                *objs]  # fmt: skip
    else:
        objs = [{"type": "sphere", "center": [0, Y0 - radius, 0], "radius": radius,
                 "material": "floor"}, *objs]  # fmt: skip
    doc = one_scene(
        objs, copy.deepcopy(EXTENT_MATERIALS),
        lights=[{"type": "point", "position": [1.5, 2.5, 1.5], "color": [0.8, 0.8, 0.8]},
                {"type": "point", "position": [-1.5, 1.2, 1.0], "color": [0.4, 0.4, 0.4]}],
        camera={"eye": [0.1, Y0 + 0.5, 1.1], "look_at": [0, Y0 + 0.08, -0.1], "up": [0, 1, 0],
                "fov_y_deg": 45},
        width=width, height=height, max_depth=5,
    )  # fmt: skip
    doc["background"] = [0.1, 0.15, 0.3]
    if case == "tiny":
        k = 1e-4 / 0.3
        doc = transformed(doc, k)
        planet = doc["objects"][0]  # back to its own radius, still touching the floor
        planet["center"] = [0.0, Y0 * k - radius, 0.0]
        planet["radius"] = radius
    elif case == "far":
        doc = transformed(doc, 1.0, (3e6, 1e6, -2e6))
    return doc


@contextlib.contextmanager
def tracer_offsets(doc: dict):
    """Within it, tests/reference_tracer.py spawns rays off the surfaces that the tracer's World of
    `doc` gives to Embree's float32 triangles (triangle meshes, convex polygons) as the tracer
    does: SPAWN_EPS · max(1, max|P'|) in the tracer's normalised space (tracer/spawn.py). Every
    other hit keeps the reference's own float64 rule (both are ~1e-13 of the hit's magnitude:
    they can only part where a ray grazes a silhouette to that precision). Tests that hold the
    tracer to the reference at 1e-6 use it."""
    import numpy as np
    import pytest
    import reference_tracer as ref

    from tracer.geometry.polygon import convex_mask, newell_normals
    from tracer.loading import load_scene
    from tracer.spawn import SPAWN_EPS
    from tracer.world import World

    world = World(load_scene(doc))
    default = ref.Scene.offset_of

    def float32(obj) -> bool:
        if isinstance(obj, ref.Triangles):
            return True
        if not isinstance(obj, ref.Polygon):
            return False
        v = np.array(obj.v)
        v = v[(v != np.roll(v, 1, axis=0)).any(axis=1)][None]  # as the World drops repeats
        return bool(convex_mask(v, newell_normals(v))[0])

    def offset_of(self, hit) -> float:
        if world.prims.tri_float64 or not float32(hit.obj):
            return default(self, hit)
        local = np.abs(world.to_local(hit.point)).max()
        return SPAWN_EPS * max(1.0, local) * world.scale

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(ref.Scene, "offset_of", offset_of)
        yield


def radiosity_scene(width: int = 48, height: int = 36) -> dict:
    """feature_scene with an emissive sphere and a coarse radiosity block (175 patches, a solve
    of ~0.1 s): every surface type takes part."""
    doc = feature_scene(width, height)
    doc["radiosity"] = {"patch_size": 0.8, "bounces": 2}
    doc["materials"]["lamp"] = {"color": [1, 1, 1], "kd": 0.5, "emission": [2, 2, 2]}
    doc["objects"].append({"type": "sphere", "center": [0, 3, -1], "radius": 0.3,
                           "material": "lamp"})  # fmt: skip
    return doc
