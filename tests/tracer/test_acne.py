"""Self-intersection ("shadow acne") at any scene scale, in the style of pbrt-v4's shapes_test.

For each primitive, alone in its World, scaled and translated: random rays find hit points; rays
spawned from them with the tracer's own offset (tracer/spawn.py) must not find their own
surface again. Rays are seeded numpy random streams, so every run checks the same rays.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from scenes import one_scene, transformed
from tracer.hits import MISS, SPHERE, TRIANGLE
from tracer.loading import load_scene
from tracer.spawn import offsets
from tracer.spawn import spawn as spawn_rays
from tracer.surfaces import surfaces
from tracer.vec import max_abs
from tracer.world import World

N = 2000  # rays shot at each primitive
PLACES = [(1e-4, 0.0), (1.0, 0.0), (1e6, 0.0), (1e-4, 1e5), (1.0, 1e5), (1e6, 1e5)]
C_SHAPE = [(0, 0), (3, 0), (3, 1), (1, 1), (1, 2), (3, 2), (3, 3), (0, 3)]
_ICO = trimesh.creation.icosphere(subdivisions=2)
OBJECTS = {
    "sphere": {"type": "sphere", "center": [0.3, -0.2, 0.1], "radius": 1},
    "cone": {"type": "cone", "base": [0, -1, 0.2], "base_radius": 1, "apex": [0.3, 1, 0],
             "apex_radius": 0.4},
    "mesh": {"type": "triangles", "vertices": (np.asarray(_ICO.vertices) * 1.2).tolist(),
             "faces": np.asarray(_ICO.faces).tolist()},
    "plane": {"type": "plane", "point": [0, 0.1, 0], "normal": [1, 2, 3]},
    "polygon": {"type": "polygon",
                "vertices": [[x - 1.5, y - 1.5, 0.3 * (x - 1.5) + 0.2 * (y - 1.5)]
                             for x, y in C_SHAPE]},
}  # fmt: skip


CASES = [
    pytest.param(kind, scale, shift, id=f"{kind}-{scale:g}-{shift:g}")
    for kind in OBJECTS
    for scale, shift in PLACES
]  # fmt: skip


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a * b).sum(axis=1)


def world_of(obj: dict, scale: float, shift: float) -> World:
    doc = one_scene([{**obj, "material": "m"}], {"m": {}}, camera={
        "eye": [0, 0, 6], "look_at": [0, 0, 0], "up": [0, 1, 0], "fov_y_deg": 40})  # fmt: skip
    return World(load_scene(transformed(doc, scale, (shift, -shift, shift))))


def hits(world: World, scale: float, shift: float, rng):
    """Random world-space rays from a sphere of radius 4 at points of the [-1.5, 1.5]³ box
    (scaled, shifted), in the tracer's normalised space; returns the surface data of the hits."""
    centre = np.array([shift, -shift, shift])
    o_w = centre + scale * 4.0 * unit(rng.normal(size=(N, 3)))
    t_w = centre + scale * rng.uniform(-1.5, 1.5, size=(N, 3))
    o, d = world.to_local(o_w), unit(t_w - o_w)
    h = world.hits.closest(o, d, np.full(N, -1))
    rows = np.flatnonzero(h.kind != MISS)
    assert rows.size > N // 10  # enough hits to mean something
    return h, rows, surfaces(world.prims, h, rows, o[rows], d[rows]), d[rows]


def spawn(world: World, s, toward_n: np.ndarray, rng):
    """Random unit directions on the side of toward_n, and their offset origins."""
    w = unit(rng.normal(size=toward_n.shape))
    w = w * np.where(dot(w, toward_n) < 0.0, -1.0, 1.0)[:, None]
    return spawn_rays(s.p, s.ng, w, s.off)[0], w


def assert_escapes(world: World, o, d, origin) -> None:
    """Nothing else in the world: the rays hit nothing, and shadow rays are not blocked."""
    h = world.hits.closest(o, d, origin)
    bad = np.flatnonzero(h.kind != MISS)
    assert bad.size == 0, f"{bad.size} self-hits, t = {h.t[bad][:5]}"
    assert np.isinf(h.t).all()
    assert not world.hits.occluded(o, d, np.full(len(o), 10.0), origin).any()


@pytest.mark.parametrize(("kind", "scale", "shift"), CASES)
def test_spawned_rays_do_not_hit_their_own_surface(kind, scale, shift):
    """Outward rays (on the side the ray came from; for the open cone, the outside of its wall)
    never meet the lone primitive again: it is convex or flat. Flat primitives are also crossed
    (a refracted ray): the same holds on the far side."""
    rng = np.random.default_rng([list(OBJECTS).index(kind), PLACES.index((scale, shift))])
    world = world_of(OBJECTS[kind], scale, shift)
    _, _, s, d = hits(world, scale, shift, rng)
    came_from = s.ng * np.where(dot(s.ng, d) > 0.0, -1.0, 1.0)[:, None]
    side = s.ng if kind == "cone" else came_from  # the cone's inside is not convex
    o2, d2 = spawn(world, s, side, rng)
    assert_escapes(world, o2, d2, s.prim)
    if kind in ("plane", "polygon"):
        o2, d2 = spawn(world, s, -came_from, rng)
        assert_escapes(world, o2, d2, s.prim)


@pytest.mark.parametrize(("scale", "shift"), PLACES)
def test_inward_sphere_rays_hit_the_far_side_at_the_chord(scale, shift):
    """From just inside the sphere (the spawn offset) a ray meets the far side at the root of
    |o + t·d − c| = r computed here as t = −b + sqrt(b² − |o − c|² + r²) (no cancellation: b < 0,
    c < 0); 1e-6 relative: both are float64 in the same normalised space (they agree to ~3e-12;
    the shortest chord of these rays is ~7e-3 of the radius)."""
    rng = np.random.default_rng(7)
    world = world_of(OBJECTS["sphere"], scale, shift)
    _, _, s, _ = hits(world, scale, shift, rng)
    o2, d2 = spawn(world, s, -s.ng, rng)
    h = world.hits.closest(o2, d2, s.prim)
    np.testing.assert_array_equal(h.kind, SPHERE)
    c, r = world.prims.sph_center[0], world.prims.sph_radius[0]
    oc = o2 - c
    b = dot(oc, d2)
    chord = -b + np.sqrt(b * b - dot(oc, oc) + r * r)
    np.testing.assert_allclose(h.t, chord, rtol=1e-6)


@pytest.mark.parametrize(("scale", "shift"), PLACES)
def test_inward_mesh_rays_hit_another_face_on_the_hull(scale, shift):
    """A closed convex mesh: rays into the interior leave through another face, at a point on the
    hull (its largest plane distance is 0, to 1e-6: Embree's float32 choice of face, ~1e-7 in the
    normalised space, refined in float64 on the face's plane)."""
    rng = np.random.default_rng(11)
    world = world_of(OBJECTS["mesh"], scale, shift)
    h0, rows, s, _ = hits(world, scale, shift, rng)
    o2, d2 = spawn(world, s, -s.ng, rng)
    h = world.hits.closest(o2, d2, s.prim)
    np.testing.assert_array_equal(h.kind, TRIANGLE)
    assert (h.idx != h0.idx[rows]).all()
    p2 = o2 + h.t[:, None] * d2
    prims = world.prims
    plane_dist = np.einsum(
        "kfi,fi->kf", p2[:, None, :] - prims.tri_corners[None, :, 0], prims.tri_ng
    )
    np.testing.assert_allclose(plane_dist.max(axis=1), 0.0, rtol=0, atol=1e-6)


@pytest.mark.parametrize(("scale", "shift"), PLACES)
def test_contact_shadow_under_a_resting_sphere(scale, shift):
    """A sphere of radius r resting on a plane: points of the plane 0.01·r from the contact point
    lie 5e-5·r under the sphere, in its shadow for a light straight above; a point 1.5·r away is
    lit. Checked with the tracer's shadow query from the tracer's spawn origin."""
    doc = one_scene(
        [{"type": "plane", "point": [0, 0, 0], "normal": [0, 1, 0], "material": "m"},
         {"type": "sphere", "center": [0, 1, 0], "radius": 1, "material": "m"}],
        {"m": {}},
        camera={"eye": [0, 2, 6], "look_at": [0, 0.5, 0], "up": [0, 1, 0], "fov_y_deg": 40},
    )  # fmt: skip
    world = World(load_scene(transformed(doc, scale, (shift, -shift, shift))))
    xz = np.array([[0.01, 0], [0, -0.01], [-0.00707, 0.00707], [1.5, 0]])
    p_w = np.array([shift, -shift, shift]) + scale * np.insert(xz, 1, 0.0, axis=1)
    light_w = p_w + [0.0, 3.0 * scale, 0.0]
    light = world.to_local(light_w)
    up = np.tile([0.0, 1.0, 0.0], (len(p_w), 1))
    # the offsets the tracer gives these floor points found by rays from 0.5·r straight above
    # (the plane's hits: tracer/surfaces.py)
    p = world.to_local(p_w)
    above = world.to_local(p_w + [0.0, 0.5 * scale, 0.0])
    size = max_abs(world.prims.plane_point[:1]).repeat(len(p))
    off = offsets(above, np.full(len(p), 0.5 * scale / world.scale), p, size)
    o = spawn_rays(p, up, up, off)[0]
    dist = np.linalg.norm(light - o, axis=1)
    blocked = world.hits.occluded(o, up, dist, np.full(len(p), -1))
    np.testing.assert_array_equal(blocked, [True, True, True, False])


def test_small_concave_polygon_far_from_the_origin_is_valid():
    """The scene-v1 contract: a coplanar polygon is valid at any scale and place (1e-4 wide, 1e5
    away: float64 still resolves it to 1e-7 of its size)."""
    doc = transformed(one_scene([{**OBJECTS["polygon"], "material": "m"}], {"m": {}}), 1e-4,
                      (1e5, -1e5, 1e5))  # fmt: skip
    assert len(load_scene(doc).objects[0].vertices) == len(C_SHAPE)
