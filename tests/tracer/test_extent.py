"""Exact at any extent (issue 13): small objects beside a huge one, against the float64 oracle.

The scenes (tests/scenes.py `extent_scene`): six objects about 0.3 across on a floor that is a
sphere of radius R ("planet"), or inside a matte sphere of radius R ("dome"); the planet scene
shrunk to 1e-4 ("tiny"), and moved 3.7e6 from the origin ("far"). tests/reference_tracer.py
renders them in float64 with offsets that follow each hit. Before issue 13 the tracer agreed on
87-97 % of these pixels (docs/accuracy.md: its spawn offset was 2e-5 of the scene's half-size,
200 units at R = 1e7, and Embree's float32 crushed the octahedron to a spike).

Tolerance: >= 99.5 % of pixels within 2/255 in every sRGB channel (the issue's target). Measured
after: 100 % in every case at 96x72 and here at 48x36; what could part the two are pixels whose
ray tree grazes a silhouette within the two tracers' different offsets (~1e-13 of the hit's
magnitude), or a checker cell edge.
"""

from __future__ import annotations

import hits_oracle
import numpy as np
import pytest
import reference_tracer

from scenes import Y0, extent_scene, one_scene
from tracer.hits import TRIANGLE
from tracer.imageio import linear_to_srgb8
from tracer.loading import load_scene
from tracer.render import render_image
from tracer.spawn import spawn
from tracer.surfaces import surfaces
from tracer.world import World

CASES = [("planet", 1e3), ("planet", 1e5), ("planet", 1e7), ("dome", 1e4), ("dome", 1e6),
         ("tiny", 1e3), ("far", 1e4)]  # fmt: skip


def share_within(img: np.ndarray, ref: np.ndarray, codes: int = 2) -> float:
    """The share of pixels whose sRGB8 codes differ by at most `codes` in every channel."""
    d = np.abs(linear_to_srgb8(img).astype(int) - linear_to_srgb8(ref).astype(int)).max(axis=2)
    return float((d <= codes).mean())


@pytest.mark.parametrize(("case", "radius"), CASES, ids=[f"{c}-{r:g}" for c, r in CASES])
def test_small_beside_huge_matches_the_float64_reference(case, radius):
    doc = extent_scene(case, radius, width=48, height=36)
    img = render_image(World(load_scene(doc)), tile_size=16)
    assert np.isfinite(img).all()
    ref = reference_tracer.reference_render(doc)
    assert share_within(img, ref) >= 0.995


def test_the_planet_scene_is_tiled_bit_identically():
    """The farm's guarantee holds with float64 triangles: any tiling gives the same bits."""
    world = World(load_scene(extent_scene("planet", 1e7, width=40, height=30)))
    assert world.prims.tri_float64
    whole = render_image(world, tile_size=64)
    for size in (1, 7):
        np.testing.assert_array_equal(render_image(world, tile_size=size), whole)


def test_a_tiny_occluder_on_a_planet_casts_its_shadow():
    """A sphere of radius 1e-4 resting on a planet of radius 1e7 (1e11 times its size), a light
    straight above: planet points 1e-6 from the contact point lie 5e-9 under the small sphere
    and are shadowed; one 1.5e-4 away is lit; points on top of the small sphere see the light
    (the planet, 2e-4 below, must not block them). Points are found by the tracer's own rays
    and spawned by its own offsets. Before issue 13 the offset (2e-5 of a half-size of 1e7)
    put every shadow ray's origin 200 units above the planet: all four were lit."""
    r, big = 1e-4, 1e7
    doc = one_scene(
        [{"type": "sphere", "center": [0, -big, 0], "radius": big, "material": "m"},
         {"type": "sphere", "center": [0, r, 0], "radius": r, "material": "m"}],
        {"m": {}},
        camera={"eye": [0, 2 * r, 6 * r], "look_at": [0, 0, 0], "up": [0, 1, 0], "fov_y_deg": 40},
    )  # fmt: skip
    world = World(load_scene(doc))
    xz = np.array([[1e-6, 0], [0, -1e-6], [-7e-7, 7e-7], [1.5e-4, 0]])
    # from above the small sphere, aimed at the floor points: the first three meet its top
    o = world.to_local(np.insert(xz, 1, 5 * r, axis=1))
    aim = world.to_local(np.insert(xz, 1, 0.0, axis=1)) - o
    aim /= np.linalg.norm(aim, axis=1, keepdims=True)
    h = world.hits.closest(o, aim, np.full(len(xz), -1))
    rows = np.flatnonzero(h.kind != 0)
    s = surfaces(world.prims, h, rows, o[rows], aim[rows])
    # the planet's points themselves: hits of rays from the side, 3e-3 away and 1e-9 up
    side = world.to_local(np.insert(xz, 1, 1e-9, axis=1) + [3e-3, 0, 0])
    aim2 = world.to_local(np.insert(xz, 1, 0.0, axis=1)) - side
    aim2 /= np.linalg.norm(aim2, axis=1, keepdims=True)
    h2 = world.hits.closest(side, aim2, np.full(len(xz), -1))
    assert (h2.idx == 0).all() and (h2.kind != 0).all()  # the planet
    s2 = surfaces(world.prims, h2, np.arange(len(xz)), side, aim2)
    light = world.to_local(np.array([[0.0, 1.0, 0.0]]))
    up = light - s2.p
    up /= np.linalg.norm(up, axis=1, keepdims=True)
    so, outward = spawn(s2.p, s2.ng, up, s2.off)
    dist = np.linalg.norm(light - so, axis=1)
    blocked = world.hits.occluded(so, up, dist * (1 - 1e-9), s2.prim, outward)
    np.testing.assert_array_equal(blocked, [True, True, True, False])
    top = s.prim == 1  # the rays from above that met the small sphere's top
    assert top.sum() == 3
    up1 = light - s.p[top]
    up1 /= np.linalg.norm(up1, axis=1, keepdims=True)
    so1, out1 = spawn(s.p[top], s.ng[top], up1, s.off[top])
    dist1 = np.linalg.norm(light - so1, axis=1)
    assert not world.hits.occluded(so1, up1, dist1 * (1 - 1e-9), s.prim[top], out1).any()


def test_float64_triangles_agree_with_the_oracle_bit_for_bit():
    """In a scene with objects float32 cannot resolve, triangles are float64 user geometry
    (Möller-Trumbore from the float64 ray, t on the plane: the oracle's formula): t, kind, index
    and barycentrics equal tests/hits_oracle.py's exactly, for rays at the octahedron and
    everything else of the planet scene, and for rays spawned off their hits."""
    world = World(load_scene(extent_scene("planet", 1e7)))
    assert world.prims.tri_float64
    rng = np.random.default_rng(13)
    n = 4000
    centre = np.array([-0.05, Y0 + 0.08, -0.28])
    o = world.to_local(centre + rng.uniform(-1, 1, (n, 3)))
    t = world.to_local(centre + rng.uniform(-0.1, 0.1, (n, 3)))
    d = t - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    none = np.full(n, -1)
    kern, want = world.hits.closest(o, d, none), hits_oracle.closest(world.prims, o, d, none)
    for field in ("t", "kind", "idx"):
        np.testing.assert_array_equal(getattr(kern, field), getattr(want, field), err_msg=field)
    tri = kern.kind == TRIANGLE  # the oracle leaves a beaten triangle's (u, v) on other hits
    assert tri.sum() > n // 20  # triangles among them
    for field in ("u", "v"):
        np.testing.assert_array_equal(getattr(kern, field)[tri], getattr(want, field)[tri])
    rows = np.flatnonzero(kern.kind != 0)
    s = surfaces(world.prims, kern, rows, o[rows], d[rows])
    w = rng.normal(size=(len(rows), 3))
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    so, outward = spawn(s.p, s.ng, w, s.off)
    k2 = world.hits.closest(so, w, s.prim, outward)
    w2 = hits_oracle.closest(world.prims, so, w, s.prim, outward)
    for field in ("t", "kind", "idx"):
        np.testing.assert_array_equal(getattr(k2, field), getattr(w2, field), err_msg=field)
    dist = np.full(len(rows), 0.5 / world.scale)
    np.testing.assert_array_equal(
        world.hits.occluded(so, w, dist, s.prim, outward),
        hits_oracle.occluded(world.prims, so, w, dist, s.prim, outward),
    )
