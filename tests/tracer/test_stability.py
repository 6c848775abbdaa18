"""The stability suite: small scenes where ray tracers' numerics fail, against the float64 oracle.

Each case renders a small scene with the tracer (16x16 tiles) and, where
tests/reference_tracer.py supports it, with the oracle (float64, one ray at a time, the same spawn
offsets as the tracer: scenes.tracer_offsets, as tests/tracer/test_images.py does). Every
render asserts that no pixel is NaN or infinite.

Tolerances: ``ATOL`` = 1e-6 where the tracer and the oracle take the same decisions (the float32
image carries 6e-8 relative; Embree's float32 is refined in float64): that is the bound of
tests/tracer/test_images.py. Where a case is built so that a few pixels sit exactly on a decision
(a ray exactly tangent, exactly at the critical angle), those pixels are named and may differ;
every other pixel must agree to ATOL.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import reference_tracer
import trimesh

from scenes import one_scene, tracer_offsets, transformed
from tracer.hits import CONE, MISS, POLYGON, SPHERE, TRIANGLE
from tracer.loading import load_scene
from tracer.render import render_image
from tracer.scene import SceneError
from tracer.world import World

ATOL = 1e-6  # tracer vs float64 oracle where both take the same decisions (module docstring)


def render(doc: dict, tile: int = 16) -> np.ndarray:
    """The tracer's image (h, w, 3) float32 of a document; asserts every pixel is finite."""
    img = render_image(World(load_scene(doc)), tile_size=tile)
    assert np.isfinite(img).all(), f"{np.count_nonzero(~np.isfinite(img))} NaN/inf values"
    return img


def oracle(doc: dict) -> np.ndarray:
    """The float64 oracle's image (h, w, 3), spawning as the tracer does (scenes.tracer_offsets);
    asserts every pixel is finite."""
    with tracer_offsets(doc):
        ref = reference_tracer.reference_render(doc)
    assert np.isfinite(ref).all()
    return ref


def differing(img: np.ndarray, ref: np.ndarray, atol: float = ATOL) -> set[tuple[int, int]]:
    """(row, col) of the pixels where the images differ by more than atol in some channel."""
    return {tuple(int(x) for x in rc) for rc in np.argwhere(np.abs(img - ref).max(axis=2) > atol)}


def agree(doc: dict, allowed: set[tuple[int, int]] = frozenset()) -> np.ndarray:
    """Render doc with both; all pixels but `allowed` agree to ATOL. Returns the tracer's image."""
    img, ref = render(doc), oracle(doc)
    bad = differing(img, ref) - set(allowed)
    assert not bad, f"{len(bad)} pixels differ from the oracle, e.g. {sorted(bad)[:8]}"
    return img


def camera(eye, look_at, fov=40.0, up=(0, 1, 0)) -> dict:
    return {"eye": list(eye), "look_at": list(look_at), "up": list(up), "fov_y_deg": fov}


DIFFUSE = {"color": [0.8, 0.6, 0.4], "ka": 0.1, "kd": 0.8, "ks": 0.3, "shininess": 20}
# checker floors lie off the cell boundaries (y = 0 is one: floor(±0/s) flickers, README)
FLOOR = {"color": [0.9, 0.9, 0.9], "ka": 0.1, "kd": 0.8,
         "checker": {"color": [0.1, 0.2, 0.3], "size": 0.5}}  # fmt: skip
GLASS = {"color": [1, 1, 1], "ka": 0.0, "kd": 0.0, "ks": 0.5, "shininess": 200, "kr": 0.1,
         "kt": 0.9, "ior": 1.5}  # fmt: skip
MIRROR = {"color": [0.2, 0.2, 0.2], "ka": 0.05, "kd": 0.1, "ks": 0.6, "shininess": 100, "kr": 0.8}


# -- rays tangent to spheres and cones -----------------------------------------------------------
def tangent_sphere_doc(width: int = 33, height: int = 9, column: int = 25) -> dict:
    """A sphere at the origin seen from (0, 0, 4) whose silhouette passes exactly (up to rounding)
    through the centres of pixels (height // 2, column) and its mirror image: for the centre row
    b = 0, the ray is normalize(a·u − n), at distance 4·a / sqrt(1 + a²) from the centre."""
    hh = math.tan(math.radians(30.0) / 2)
    a = -hh * width / height + 2 * hh * width / height * (column + 0.5) / width
    radius = 4.0 * a / math.sqrt(1.0 + a * a)
    return one_scene(
        [{"type": "sphere", "center": [0, 0, 0], "radius": radius, "material": "m"}],
        {"m": DIFFUSE}, camera=camera((0, 0, 4), (0, 0, 0), 30.0), width=width, height=height,
    )  # fmt: skip


def test_pixel_rays_exactly_tangent_to_a_sphere():
    """Only the two exactly-tangent pixels may go either way (hit or miss: both are right); every
    other pixel agrees with the oracle to ATOL."""
    doc = tangent_sphere_doc()
    h, c = doc["image"]["height"] // 2, 25
    agree(doc, allowed={(h, c), (h, doc["image"]["width"] - 1 - c)})


def world_rays(world: World, o_w: np.ndarray, d_w: np.ndarray):
    """Closest hits of world-space rays (o, unit d) in the world's normalised space."""
    n = len(o_w)
    return world.hits.closest(world.to_local(o_w), d_w, np.full(n, -1))


@pytest.mark.parametrize(("scale", "shift"), [(1.0, 0.0), (1e-4, 0.0), (1e6, 0.0), (1e6, 1e5)])
def test_rays_grazing_a_sphere_inside_and_outside_the_silhouette(scale, shift):
    """Rays along +x at distance r·(1 − δ) and r·(1 + δ) from the centre of a sphere, δ = 1e-9 and
    1e-12: inside they hit (at the chord's near end, |P − C| = r to 1e-9 relative), outside they
    miss; exactly at r (a double root) either is right but t must be the tangent point's. The
    stable discriminant r² − |oc − b·d|² keeps 1e-12 of r² where b² − c would cancel it away.
    (Placements where world coordinates cannot hold 1e-12 of the radius, e.g. 1e-4 wide at 1e5,
    are left out: there the rays themselves cannot be written down.)"""
    c = np.array([shift, -shift, shift])
    sphere = {"type": "sphere", "center": [0, 0, 0], "radius": 1, "material": "m"}
    doc = transformed(one_scene([sphere], {"m": {}}), scale, (shift, -shift, shift))
    world = World(load_scene(doc))
    offs = np.array([1 - 1e-9, 1 - 1e-12, 1.0, 1 + 1e-12, 1 + 1e-9])
    o_w = c + scale * np.stack([np.full(5, -3.0), offs, np.zeros(5)], axis=1)
    d_w = np.tile([1.0, 0.0, 0.0], (5, 1))
    h = world_rays(world, o_w, d_w)
    assert (h.kind[:2] == SPHERE).all() and (h.kind[3:] == MISS).all()
    hit = h.kind == SPHERE
    p = world.to_world(world.to_local(o_w[hit]) + h.t[hit][:, None] * d_w[hit])
    np.testing.assert_allclose(np.linalg.norm(p - c, axis=1), scale, rtol=1e-9)
    np.testing.assert_allclose(p[:, 0], c[0], rtol=0, atol=scale * 1e-4 + abs(shift) * 1e-15)


@pytest.mark.parametrize("apex_radius", [1.0, 0.5])
def test_rays_grazing_a_cone_wall(apex_radius):
    """A cylinder (apex radius 1) and a truncated cone (apex radius 0.5) from y = −1 to 1: rays
    along +x in the plane y = 0 at distance r·(1 ∓ 1e-9) and r·(1 ∓ 1e-12) from the axis (r the
    radius at y = 0) hit inside and miss outside; hits lie on the wall (radius r to 1e-8)."""
    doc = one_scene([{"type": "cone", "base": [0, -1, 0], "base_radius": 1, "apex": [0, 1, 0],
                      "apex_radius": apex_radius, "material": "m"}], {"m": {}})  # fmt: skip
    world = World(load_scene(doc))
    r1 = (1.0 + apex_radius) / 2.0  # radius at y = 0, halfway up
    offs = np.array([1 - 1e-9, 1 - 1e-12, 1 + 1e-12, 1 + 1e-9]) * r1
    o_w = np.stack([np.full(4, -3.0), np.zeros(4), offs], axis=1)
    h = world_rays(world, o_w, np.tile([1.0, 0.0, 0.0], (4, 1)))
    np.testing.assert_array_equal(h.kind, [CONE, CONE, MISS, MISS])
    p = world.to_world(world.to_local(o_w[:2]) + h.t[:2, None] * np.array([1.0, 0, 0]))
    np.testing.assert_allclose(np.hypot(p[:, 0], p[:, 2]), r1, rtol=1e-8)


# -- grazing angles on planes and triangles ------------------------------------------------------
def grazing_doc(floor: str, height: float = 1e-3) -> dict:
    """The eye `height` above a checker floor y = −0.1 (a plane, or a 40 x 40 quad of two
    triangles) looking at the horizon: the lower half of the image sees the floor at angles down
    to ~0.3°/pixel; a mirror ball resting on the floor reflects it."""
    y = -0.1
    if floor == "plane":
        obj = {"type": "plane", "point": [0, y, 0], "normal": [0, 1, 0], "material": "floor"}
    else:
        obj = {"type": "triangles", "material": "floor",
               "vertices": [[-20, y, 5], [20, y, 5], [20, y, -35], [-20, y, -35]],
               "faces": [[0, 1, 2], [0, 2, 3]]}  # fmt: skip
    # radius 0.5: the scene is >= 1 wide, so the oracle's offset (relative to a size of at least
    # 1) is the tracer's (relative to the bounding box)
    ball = {"type": "sphere", "center": [0.6, y + 0.5, -3], "radius": 0.5, "material": "m"}
    return one_scene(
        [obj, ball], {"floor": FLOOR, "m": MIRROR},
        lights=[{"type": "point", "position": [1, 4, -2]}],
        camera=camera((0, y + height, 0), (0, y + height, -1), 30.0), width=48, height=32,
    )  # fmt: skip


@pytest.mark.parametrize("floor", ["plane", "triangles"])
def test_grazing_floor_matches_the_oracle(floor):
    """Grazing eye rays, and the mirror ball's reflections of the floor: every pixel agrees with
    the oracle. The quad's diagonal runs through the view: a non-watertight triangle test would
    let grazing rays through it (background pixels)."""
    agree(grazing_doc(floor))


# -- rays starting inside spheres; the camera inside an object -----------------------------------
INSIDE_LIGHT = [{"type": "point", "position": [0.2, 0.3, 0.1], "color": [0.9, 0.8, 0.7]}]


def inside_doc(obj: dict, eye=(0.1, -0.2, 0.3), look=(0.4, 0.1, -1.0)) -> dict:
    return one_scene([{**obj, "material": "m"}], {"m": DIFFUSE}, lights=INSIDE_LIGHT,
                     camera=camera(eye, look, 90.0), width=32, height=24)  # fmt: skip


_ICO = trimesh.creation.icosphere(subdivisions=1)  # 80 faces: the oracle tests each per ray


@pytest.mark.parametrize(
    "obj",
    [
        {"type": "sphere", "center": [0, 0, 0], "radius": 1},
        {"type": "cone", "base": [0, -1, 0], "base_radius": 1, "apex": [0, 1, 0],
         "apex_radius": 1},
        {"type": "cone", "base": [0, -1, 0], "base_radius": 1.2, "apex": [0, 1.5, 0],
         "apex_radius": 0.4},
        {"type": "triangles", "vertices": (np.asarray(_ICO.vertices) * 1.2).tolist(),
         "faces": np.asarray(_ICO.faces).tolist()},
    ],
    ids=["sphere", "cylinder", "cone", "icosphere"],
)  # fmt: skip
def test_camera_inside_an_object(obj):
    """Eye rays start inside (the tracer tests the hulls holding the eye up front); the light
    inside too: the inner walls are lit, the open ends of the cylinder and cone show the
    background. Every pixel agrees with the oracle."""
    agree(inside_doc(obj))


def test_camera_inside_a_mirror_sphere():
    """Every ray bounces inside the sphere until max_depth: secondary rays start inside it at
    every level. Agrees with the oracle at depths 1 and 6."""
    for depth in (1, 6):
        doc = inside_doc({"type": "sphere", "center": [0, 0, 0], "radius": 1})
        doc["materials"]["m"] = MIRROR
        doc["image"]["max_depth"] = depth
        agree(doc)


# -- total internal reflection at and around the critical angle ----------------------------------
def interface_doc(tilt_deg: float, half_width_deg: float = 5.0, width: int = 41) -> dict:
    """The eye inside glass (z < 0 under the plane z = 0, ior 1.5, normal +z) looks up at the
    interface, its view axis `tilt_deg` off the normal, ±half_width_deg across the image.
    Refracted rays see a red ceiling (z = 6, lit from above), totally reflected ones a checker
    floor (z = −5.9, lit from below). Ceiling and floor are finite squares that bound every hit
    point, so the tracer's and the oracle's spawn offsets (relative to the scene's bounding box)
    are the same."""
    height = 5
    t = math.radians(tilt_deg)
    fov = 2 * math.degrees(math.atan(math.tan(math.radians(half_width_deg)) * height / width))

    def square(z: float, up: bool) -> list:
        quad = [[-10, -40, z], [70, -40, z], [70, 40, z], [-10, 40, z]]
        return quad if up else quad[::-1]

    return one_scene(
        [{"type": "plane", "point": [0, 0, 0], "normal": [0, 0, 1], "material": "glass"},
         {"type": "polygon", "vertices": square(6, False), "material": "red"},
         {"type": "polygon", "vertices": square(-5.9, True), "material": "floor"}],
        {"glass": {"color": [1, 1, 1], "ka": 0, "kd": 0, "kt": 1, "ior": 1.5},
         "red": {"color": [0.9, 0.2, 0.1], "kd": 0.8}, "floor": FLOOR},
        lights=[{"type": "point", "position": [3, 1, 4]},
                {"type": "point", "position": [2, 1, -4]}],
        camera=camera((0, 0, -1), (math.sin(t), 0, -1 + math.cos(t)), fov),
        width=width, height=height, max_depth=3,
    )  # fmt: skip


def test_total_internal_reflection_around_the_critical_angle():
    """The view axis at the critical angle asin(1/1.5) = 41.81°, ±5° across the image: the right
    half refracts out (ceiling), the left half is totally reflected (floor). The centre pixel's
    ray is at the critical angle up to rounding: it may go either way (grazing refraction or TIR);
    every other pixel agrees with the oracle."""
    crit = math.degrees(math.asin(1 / 1.5))
    doc = interface_doc(crit)
    img = agree(doc, allowed={(2, 20)})
    left, right = img[2, 2], img[2, -3]
    assert right[0] > 2 * right[2] and not left[0] > 2 * left[2]  # red ceiling, grey floor


# -- nested and touching dielectrics -------------------------------------------------------------
def dielectric_doc(objects: list, width: int = 40, height: int = 30) -> dict:
    return one_scene(
        [{"type": "plane", "point": [0, -1.001, 0], "normal": [0, 1, 0], "material": "floor"},
         *objects],
        {"floor": FLOOR, "glass": GLASS, "water": {**GLASS, "ior": 1.33},
         "bubble": {**GLASS, "ior": 1 / 1.5}},
        lights=[{"type": "point", "position": [3, 5, 6]}],
        camera=camera((0, 0.5, 5), (0, 0, 0), 45.0), width=width, height=height, max_depth=6,
    )  # fmt: skip


@pytest.mark.parametrize(
    "objects",
    [
        [{"type": "sphere", "center": [0, 0, 0], "radius": 1, "material": "glass"},
         {"type": "sphere", "center": [0, 0, 0], "radius": 0.5, "material": "water"}],
        [{"type": "sphere", "center": [0, 0, 0], "radius": 1, "material": "glass"},
         {"type": "sphere", "center": [0.2, 0.1, 0.3], "radius": 0.4, "material": "bubble"}],
        [{"type": "sphere", "center": [-0.5, 0, 0], "radius": 0.5, "material": "glass"},
         {"type": "sphere", "center": [0.5, 0, 0], "radius": 0.5, "material": "glass"}],
        [{"type": "sphere", "center": [-0.4, 0, 0], "radius": 0.6, "material": "glass"},
         {"type": "sphere", "center": [0.4, 0, 0], "radius": 0.6, "material": "water"}],
        [{"type": "sphere", "center": [0, 0, 0], "radius": 1, "material": "glass"},
         {"type": "sphere", "center": [0, 0.5, 0], "radius": 0.5, "material": "water"}],
    ],
    ids=["concentric", "off-centre-bubble", "touching", "overlapping", "internally-tangent"],
)  # fmt: skip
def test_nested_and_touching_dielectrics(objects):
    """Refraction trees through spheres inside, touching and overlapping others (scene-v1's rule:
    1/ior entering, ior leaving each surface, no medium stack): every pixel agrees with the
    oracle, including those whose rays pass next to the contact points."""
    agree(dielectric_doc(objects))


# -- coincident coplanar surfaces ----------------------------------------------------------------
def coplanar_doc(objects: list, materials: dict) -> dict:
    return one_scene(objects, materials, lights=[{"type": "point", "position": [1, 4, 3]}],
                     camera=camera((0, 2, 3), (0, 0, 0), 50.0), width=40, height=30)  # fmt: skip


RED = {"color": [0.9, 0.1, 0.1], "kd": 0.8}
BLUE = {"color": [0.1, 0.1, 0.9], "kd": 0.8}


def test_coincident_planes_first_object_wins():
    """Two planes in the same place: the first in the document wins everywhere (both tracers
    keep the first of equal t), including in the mirror sphere's reflection of them."""
    doc = coplanar_doc(
        [{"type": "plane", "point": [0, 0, 0], "normal": [0, 1, 0], "material": "red"},
         {"type": "plane", "point": [0, 0, 0], "normal": [0, 1, 0], "material": "blue"},
         {"type": "sphere", "center": [0, 0.5, -0.5], "radius": 0.5, "material": "mirror"}],
        {"red": RED, "blue": BLUE, "mirror": MIRROR},
    )  # fmt: skip
    img = agree(doc)
    assert (img[..., 2] <= img[..., 0] + 0.2).all()  # no blue anywhere


def test_overlapping_coplanar_polygons_and_triangles_have_no_holes():
    """A red triangle quad and a blue concave polygon in the plane y = 0.5, half overlapping:
    every pixel shows what the oracle shows for the quad alone or the polygon alone (in their
    overlap: either, z-fighting is allowed), never the background through a hole, and the image
    is the same whatever the tiling. No floor: nothing but the two surfaces, so each pixel's value
    alone says which one it shows."""
    quad = {"type": "triangles", "material": "red",
            "vertices": [[-1, 0.5, -1], [0.5, 0.5, -1], [0.5, 0.5, 0.5], [-1, 0.5, 0.5]],
            "faces": [[0, 2, 1], [0, 3, 2]]}  # fmt: skip
    poly = {"type": "polygon", "material": "blue",
            "vertices": [[-0.5, 0.5, -0.5], [1, 0.5, -0.5], [1, 0.5, 1], [0.25, 0.5, 0.25],
                         [-0.5, 0.5, 1]]}  # fmt: skip
    mats = {"red": RED, "blue": BLUE}
    both = coplanar_doc([quad, poly], mats)
    img = render(both)
    np.testing.assert_array_equal(render(both, tile=7), img)
    bg = np.array(both["background"])
    only_quad = oracle(coplanar_doc([quad], mats))
    only_poly = oracle(coplanar_doc([poly], mats))
    in_quad = np.abs(only_quad - bg).max(axis=2) > 1e-3
    in_poly = np.abs(only_poly - bg).max(axis=2) > 1e-3
    d_quad = np.abs(img - only_quad).max(axis=2)
    d_poly = np.abs(img - only_poly).max(axis=2)
    d = np.where(in_quad & in_poly, np.minimum(d_quad, d_poly), np.where(in_quad, d_quad, d_poly))
    assert (d <= ATOL).all(), np.argwhere(d > ATOL)[:8]
    assert in_quad.any() and in_poly.any() and (in_quad & in_poly).any()


def test_a_surface_a_hair_behind_a_non_convex_polygons_plane_is_hit():
    """A triangle quad 3e-7 (normalised) behind a non-convex polygon's plane (and a second,
    overlapping coplanar polygon): every ray aimed at the quad outside the polygons must hit the
    quad, and shadow segments through it are blocked. (The old numpy hull walk stepped past a
    polygon's bounding rectangle and jumped such a quad unless it tested "coplanar partners".)"""
    quad = {"type": "triangles", "material": "red",
            "vertices": [[-1, 0, -1], [1, 0, -1], [1, 0, 1], [-1, 0, 1]],
            "faces": [[0, 2, 1], [0, 3, 2]]}  # fmt: skip
    notch = [[-0.8, 0, -0.8], [0.8, 0, -0.8], [0.8, 0, 0.8], [0, 0, 0], [-0.8, 0, 0.8]]
    doc = coplanar_doc([quad], {"red": RED, "blue": BLUE})
    world = World(load_scene(doc))
    lift = 3e-7 * world.scale  # the polygon (and its rectangle) in front of the quad
    poly = {"type": "polygon", "material": "blue", "vertices": [[x, lift, z] for x, _, z in notch]}
    other = {
        "type": "polygon",
        "material": "blue",  # coplanar with it, overlapping: a partner
        "vertices": [[x + 0.1, lift, z] for x, _, z in notch],
    }
    above = {
        "type": "triangles",
        "material": "red",  # 0.1 above: not a partner
        "vertices": [[-1, 0.1, -1], [-0.9, 0.1, -1], [-1, 0.1, -0.9]],
        "faces": [[0, 1, 2]],
    }
    world = World(load_scene(coplanar_doc([quad, poly, other, above], {"red": RED, "blue": BLUE})))
    hits_stage = world.hits
    # rays straight down at points of the quad inside the rectangle but outside both polygons
    xz = np.array([[0.0, 0.4], [0.05, 0.6], [-0.05, 0.75], [0.02, 0.3]])
    target = np.column_stack([xz[:, 0], np.zeros(len(xz)), xz[:, 1]])
    o = world.to_local(target + [0.0, 1.0, 0.0])
    d = np.tile([0.0, -1.0, 0.0], (len(xz), 1))
    origin = np.full(len(xz), -1)
    hits = hits_stage.closest(o, d, origin)
    assert (hits.kind == TRIANGLE).all() and set(hits.idx.tolist()) <= {0, 1}
    np.testing.assert_allclose(world.to_world(o + hits.t[:, None] * d), target, atol=1e-9)
    past = np.full(len(xz), 2.0 / world.scale)  # shadow segments through the quad
    assert hits_stage.occluded(o, d, past, origin).all()
    short = np.full(len(xz), 0.5 / world.scale)  # segments ending above everything
    assert not hits_stage.occluded(o, d, short, origin).any()


def test_a_non_convex_polygon_a_hair_behind_another_is_hit():
    """The same with two non-convex polygons and no triangle (gears_s4 stacks its gears so):
    the second polygon, 3e-7 behind the first's plane, is its partner and is hit."""
    notch = [[-0.8, 0, -0.8], [0.8, 0, -0.8], [0.8, 0, 0.8], [0, 0, 0], [-0.8, 0, 0.8]]
    back = {"type": "polygon", "material": "red", "vertices": [[x, 0, -z] for x, _, z in notch]}
    doc = coplanar_doc([back], {"red": RED, "blue": BLUE})
    lift = 3e-7 * World(load_scene(doc)).scale
    front = {"type": "polygon", "material": "blue",
             "vertices": [[x, lift, z] for x, _, z in notch]}  # fmt: skip
    world = World(load_scene(coplanar_doc([back, front], {"red": RED, "blue": BLUE})))
    xz = np.array([[0.0, 0.5], [0.05, 0.6], [-0.05, 0.75]])  # in back, outside front
    o = world.to_local(np.column_stack([xz[:, 0], np.ones(len(xz)), xz[:, 1]]))
    d = np.tile([0.0, -1.0, 0.0], (len(xz), 1))
    hits = world.hits.closest(o, d, np.full(len(xz), -1))
    assert (hits.kind == POLYGON).all() and (hits.idx == 0).all()


def test_decal_on_a_plane():
    """A triangle lying in the floor plane: its pixels show either the floor or the triangle
    (z-fighting is allowed), never a blend, NaN or a self-shadow: the floor around it and its
    shadow-free lit pixels agree with the oracle's floor-alone or triangle-alone values."""
    floor = {"type": "plane", "point": [0, 0, 0], "normal": [0, 1, 0], "material": "dark"}
    tri = {"type": "triangles", "material": "red", "vertices": [[-1, 0, 0.5], [1, 0, 0.5],
           [0, 0, -1]], "faces": [[0, 1, 2]]}  # fmt: skip
    mats = {"red": RED, "dark": {"color": [0.3, 0.3, 0.3], "kd": 0.5}}
    img = render(coplanar_doc([floor, tri], mats))
    a = oracle(coplanar_doc([floor], mats))
    b = oracle(coplanar_doc([tri, floor], mats))  # the oracle keeps the first of equal t
    d = np.minimum(np.abs(img - a).max(axis=2), np.abs(img - b).max(axis=2))
    assert (d <= ATOL).all(), np.argwhere(d > ATOL)[:8]


# -- degenerate triangles and polygons -----------------------------------------------------------
def test_zero_area_triangles_are_dropped():
    """Faces with a repeated vertex or three collinear vertices (zero area) mixed with good ones:
    no crash, no NaN, and the image is the oracle's (which skips zero-area faces too)."""
    verts = [[-1, 0, 0], [1, 0, 0], [0, 1.5, 0], [0.5, 0, 0], [0, 0, 0]]
    faces = [[0, 1, 2], [0, 0, 1], [0, 3, 1], [2, 2, 2], [0, 4, 3], [4, 1, 2]]
    doc = one_scene([{"type": "triangles", "vertices": verts, "faces": faces, "material": "m",
                      "normals": [[0, 0, 1]] * 5}], {"m": DIFFUSE})  # fmt: skip
    agree(doc)


def test_an_object_of_only_zero_area_triangles():
    """Nothing to hit: the image is the background (and a floor), as in the oracle."""
    doc = one_scene(
        [{"type": "plane", "point": [0, -1, 0], "normal": [0, 1, 0], "material": "m"},
         {"type": "triangles", "vertices": [[0, 0, 0], [1, 1, 1], [2, 2, 2]], "faces": [[0, 1, 2]],
          "material": "m"}],
        {"m": DIFFUSE},
    )  # fmt: skip
    agree(doc)


def test_normals_that_cancel_give_finite_shading():
    """Vertex normals +z, −z and +x: along the first edge their interpolation passes through zero;
    the shading normal there is whatever normalising a tiny vector gives, but never NaN."""
    doc = one_scene([{"type": "triangles", "vertices": [[-1.5, -1, 0], [1.5, -1, 0], [0, 1.2, 0]],
                      "faces": [[0, 1, 2]], "normals": [[0, 0, 1], [0, 0, -1], [1, 0, 0]],
                      "material": "m"}], {"m": {**DIFFUSE, "kr": 0.5}})  # fmt: skip
    render(doc)


@pytest.mark.parametrize(
    "vertices",
    [
        [[-1, -1, 0], [1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]],  # repeated vertex
        [[-1, -1, 0], [0, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]],  # a 180° vertex
        [[-1, -1, 0], [1, -1, 0], [0, 0, 0], [0, 0, 0], [1, 1, 0], [-1, 1, 0]],  # concave, twice
    ],
    ids=["repeated-vertex", "straight-vertex", "concave-repeated"],
)
def test_polygons_with_zero_length_edges_or_straight_vertices(vertices):
    """Valid polygons whose edges include a zero-length one or a straight angle: the crossing
    test and the convex fan give the oracle's image."""
    agree(one_scene([{"type": "polygon", "vertices": vertices, "material": "m"}], {"m": DIFFUSE}))


def test_zero_area_polygon_is_rejected_at_load():
    """A polygon whose vertices are all collinear has no plane: the loader rejects it (the
    tracer never sees one)."""
    doc = one_scene([{"type": "polygon", "vertices": [[0, 0, 0], [1, 1, 0], [3, 3, 0]],
                      "material": "m"}], {"m": {}})  # fmt: skip
    with pytest.raises(SceneError, match="degenerate"):
        load_scene(doc)


# -- polygon vertices exactly on the crossing ray ------------------------------------------------
def pixel_grid_doc(vertices: list, n: int = 16) -> dict:
    """A polygon in the plane z = 0 seen straight down from (0, 0, 1) with a 90° square view, n x n
    pixels: pixel (r, c)'s centre ray meets the plane at about ((2c + 1 − n)/n, (n − 1 − 2r)/n),
    to rounding (tan 45° = 0.9999999999999999), so vertices placed there lie on the +u' rays of
    every pixel of their row to their left."""
    return one_scene([{"type": "polygon", "vertices": vertices, "material": "m"}],
                     {"m": DIFFUSE}, lights=[{"type": "point", "position": [0.3, 0.2, 2]}],
                     camera=camera((0, 0, 1), (0, 0, 0), 90.0), width=n, height=n)  # fmt: skip


def grid(r: int, c: int, n: int = 16) -> list[float]:
    return [(2 * c + 1 - n) / n, (n - 1 - 2 * r) / n, 0.0]


CONCAVE = [(14, 1), (13, 14), (1, 13), (7, 8), (2, 2)]  # (7, 8): a reflex vertex, lowest of two
STAR = [(2, 8), (6, 11), (5, 15), (9, 12), (14, 13), (11, 8), (15, 3), (9, 4), (4, 1), (7, 5)]
FAN = [(14, 1), (13, 12), (6, 13), (1, 9), (3, 2)]  # convex; the diagonal to (6, 13) crosses
# pixel centres (12, 4), (10, 7), (8, 10)


@pytest.mark.parametrize("pixels", [CONCAVE, STAR, FAN], ids=["concave", "star", "convex-fan"])
def test_polygon_vertices_on_the_crossing_ray(pixels):
    """Every vertex at a pixel centre, so every pixel left of a vertex in its row has its +u' ray
    through that vertex (passing vertices and extremal ones, the concave polygon's reflex vertex
    among them). A vertex on the +u' axis counts once (v' >= 0 is above), so whichever side
    rounding puts it on, a pixel is inside exactly when the oracle says so. The boundary passes
    through no pixel centre but the vertices' own (each edge's (Δrow, Δcol) is coprime, checked
    below), so only those pixels, exactly on the boundary, may go either way. The convex polygon
    is a fan of triangles in Embree: pixels on its internal diagonal must not fall through."""
    n = len(pixels)
    for (r0, c0), (r1, c1) in zip(pixels, pixels[1:] + pixels[:1], strict=True):
        assert math.gcd(abs(r1 - r0), abs(c1 - c0)) == 1, ((r0, c0), (r1, c1))
    img = agree(pixel_grid_doc([grid(r, c) for r, c in pixels]), allowed=set(pixels))
    if pixels is FAN:
        lit = img[[12, 10, 8], [4, 7, 10]]
        assert (lit > 0.1).all() and n == 5  # the diagonal's pixels show the polygon


# -- a light exactly on a surface ----------------------------------------------------------------
@pytest.mark.parametrize(
    "light",
    [[0.3, 0.0, 0.5], [0.0, 1.0, 0.0], [0.0, 0.5, 0.5]],
    ids=["on-the-floor", "on-top-of-the-sphere", "on-the-sphere-side"],
)
def test_light_exactly_on_a_surface(light, monkeypatch):
    """A light on the floor (N·L = 0 on the floor itself: unlit) or on the sphere's surface (at its
    top, on its side). A surface through the light touches every shadow segment at its end: by the
    tracer's rule (shading.SHADOW_BIAS) an occluder must lie 1e-9 (relative) short of the light to
    count, so the oracle is given the same rule here (its own in_shadow has no such margin and
    decides the touching cases by rounding). Then: sphere points facing a light on the floor are
    lit; floor points whose segment to the light on top of the sphere cuts through the sphere just
    before the light are shadowed; floor points in front of the side light's tangent plane are
    lit. At P = L the light direction is 0/0, which must not give NaN. The scene is lifted by 0.1
    off the checker's y = 0 boundary."""

    def in_shadow(self, hit, light_pos) -> bool:
        o = self.spawn(hit, light_pos - hit.point)
        seg = light_pos - o
        dist = math.sqrt(reference_tracer.dot(seg, seg))
        blocker = self.intersect(o, seg / dist)
        return blocker is not None and blocker.t < dist * (1.0 - 1e-9)

    monkeypatch.setattr(reference_tracer.Scene, "in_shadow", in_shadow)
    doc = one_scene(
        [{"type": "plane", "point": [0, 0, 0], "normal": [0, 1, 0], "material": "floor"},
         {"type": "sphere", "center": [0, 0.5, 0], "radius": 0.5, "material": "m"}],
        {"floor": FLOOR, "m": DIFFUSE},
        lights=[{"type": "point", "position": light}, {"type": "point", "position": [2, 3, 4],
                                                        "color": [0.3, 0.3, 0.3]}],
        camera=camera((0, 1.5, 3), (0, 0.4, 0), 45.0), width=40, height=30,
    )  # fmt: skip
    agree(transformed(doc, 1.0, (0.0, 0.1, 0.0)))


# -- scene scales 1e-4 to 1e6, translations up to 1e5: no acne -----------------------------------
def contact_doc() -> dict:
    """Everything touching something: a sphere resting on the floor, a cone standing on it, two
    spheres touching, a glass sphere on the floor, a mirror polygon standing on it, low lights;
    lifted by 0.1 off the checker's y = 0 boundary."""
    doc = one_scene(
        [{"type": "plane", "point": [0, 0, 0], "normal": [0, 1, 0], "material": "floor"},
         {"type": "sphere", "center": [-1, 0.5, 0], "radius": 0.5, "material": "m"},
         {"type": "sphere", "center": [-1, 1.5, 0], "radius": 0.5, "material": "m"},
         {"type": "sphere", "center": [0.4, 0.4, 0.6], "radius": 0.4, "material": "glass"},
         {"type": "cone", "base": [1.2, 0, -0.2], "base_radius": 0.35, "apex": [1.2, 1.1, -0.2],
          "apex_radius": 0.05, "material": "m"},
         {"type": "polygon", "material": "mirror",
          "vertices": [[-2, 0, -1], [2, 0, -1], [2, 1.4, -1], [0, 0.7, -1], [-2, 1.4, -1]]}],
        {"floor": FLOOR, "m": DIFFUSE, "glass": GLASS, "mirror": MIRROR},
        lights=[{"type": "point", "position": [4, 1.0, 3]},
                {"type": "point", "position": [-3, 0.6, 2], "color": [0.4, 0.4, 0.5]}],
        camera=camera((0, 1.2, 4.5), (0, 0.5, 0), 45.0), width=48, height=36, max_depth=4,
    )  # fmt: skip
    return transformed(doc, 1.0, (0.0, 0.1, 0.0))


@pytest.fixture(scope="module")
def contact_oracle() -> np.ndarray:
    return oracle(contact_doc())


@pytest.mark.parametrize(
    ("scale", "shift"),
    [(1.0, 0.0), (1e-4, 0.0), (1e6, 0.0), (1.0, 1e5), (1e-4, 1e5), (1e2, 1e5)],
)
def test_no_acne_at_any_scale(contact_oracle, scale, shift):
    """The contact scene scaled and moved, against the oracle at scale 1 (the oracle's own
    offsets are relative to a size of at least 1, so it cannot be run at 1e-4). Acne — a surface
    shadowing or reflecting itself — changes a pixel by a light's share, >= 0.05 here; float64
    rounding of the normalised-space map moves pixels by < 1e-5 (tests/tracer/test_images.py).
    So: the share of pixels off by more than 1e-3 (acne) is exactly 0, and all but the
    silhouette-grazing ones agree to 1e-5. Each shift is an even number of checker cells
    (0.5·scale) on every axis: the world-anchored checker maps onto itself (1e5 at scale 1e6
    would move it by 0.2 cell)."""
    doc = transformed(contact_doc(), scale, (shift, shift, shift))  # the floor stays off y = 0
    img = render(doc)
    d = np.abs(img - contact_oracle).max(axis=2)
    acne = np.count_nonzero(d > 1e-3) / d.size
    assert acne == 0.0, np.argwhere(d > 1e-3)[:8]
    assert np.count_nonzero(d > 1e-5) <= 2, np.argwhere(d > 1e-5)
