"""Each formula of the lecture (seed 000) against the tracer's own functions.

Tolerances: 1e-12 where a handful of float64 operations on O(1) numbers separate the tracer from
the closed form; 1e-6 where Embree's float32 (u, v) or the float32 image are involved (float32
carries 6e-8 relative, so 1e-6 leaves a factor 16 of margin).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from scenes import one_scene
from tracer.geometry import cone, plane, sphere, triangle
from tracer.geometry.polygon import Polygons
from tracer.hits import PLANE, TRIANGLE
from tracer.loading import load_scene
from tracer.render import render_tile
from tracer.shading import reflect, refract, surface_color
from tracer.surfaces import surfaces
from tracer.world import World

rows = np.atleast_2d


def unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


# -- ray/sphere: the five cases of the slide ----------------------------------------------------


@pytest.mark.parametrize(
    ("center", "origin", "expected"),
    [
        ((0, 0, -5), (0, 0, 0), 4.0),  # 1. two hits ahead (t = 4, 6): the near one
        ((1, 0, -5), (0, 0, 0), 5.0),  # 2. tangent: the double root
        ((0, 0, 5), (0, 0, 0), math.inf),  # 3. both roots behind (t = -4, -6)
        ((0, 0, 0), (0, 0, 0.5), 1.5),  # 4. origin inside (t = -0.5, 1.5): the far root
        ((2, 0, -5), (0, 0, 0), math.inf),  # 5. miss (discriminant < 0)
    ],
)
def test_sphere_five_cases(center, origin, expected):
    """Unit sphere, ray along -z; 1e-12: a few float64 operations on numbers of size ~5."""
    t = sphere.intersect(rows(center) * 1.0, np.ones(1), rows(origin) * 1.0, rows((0.0, 0, -1)))
    np.testing.assert_allclose(t, [expected], rtol=0, atol=1e-12)


@pytest.mark.parametrize("offset", [0.0, 0.6e-3])
def test_sphere_far_and_small_keeps_precision(offset):
    """r = 1e-3 at distance 1e4: the textbook b² − c cancels 1e8 against 1e8 and keeps nothing
    of r² = 1e-6; the stable form must give 1e4 − sqrt(r² − offset²) to 1e-9 relative."""
    r = 1e-3
    t = sphere.intersect(rows((0.0, offset, -1e4)), np.array([r]), rows((0.0, 0, 0)),
                         rows((0.0, 0, -1)))  # fmt: skip
    np.testing.assert_allclose(t, [1e4 - math.sqrt(r * r - offset * offset)], rtol=1e-9)


def test_sphere_normal():
    """N = (P − C) / r; exact for a point on an axis."""
    n = sphere.normal(rows((1.0, 2, 3)), np.array([2.0]), rows((1.0, 2, 1)))
    np.testing.assert_array_equal(n, [[0, 0, -1]])


# -- ray/plane ----------------------------------------------------------------------------------


def test_plane_hit_parallel_and_behind():
    """t = −(N·Ro + D)/(N·Rd) for z = −3: 3 straight down, 3/0.8 along (0, 0.6, −0.8)
    (1e-15: one division); parallel (N·Rd = 0) and the plane behind the origin give inf."""
    p, n = np.array([0.0, 0, -3]), np.array([0.0, 0, 1])
    o = np.zeros((4, 3))
    d = np.array([[0, 0, -1], [0, 0.6, -0.8], [1, 0, 0], [0, 0, 1]], dtype=np.float64)
    np.testing.assert_allclose(plane.intersect(p, n, o, d), [3, 3.75, np.inf, np.inf], atol=1e-15)
    # the normal's orientation does not matter for the intersection
    np.testing.assert_allclose(plane.intersect(p, -n, o, d), [3, 3.75, np.inf, np.inf], atol=1e-15)


# -- cone / cylinder ----------------------------------------------------------------------------


def cone_t(r0, r1, o, d):
    """Open cone with base (0, 0, 0), apex (0, 2, 0), radii r0 → r1, one ray."""
    base, axis, h = rows((0.0, 0, 0)), rows((0.0, 1, 0)), np.array([2.0])
    return cone.intersect(base, axis, h, np.array([r0]), np.array([(r1 - r0) / h[0]]),
                          rows(o) * 1.0, unit(rows(d)))[0]  # fmt: skip


@pytest.mark.parametrize(
    ("r0", "r1", "o", "d", "expected"),
    [
        (1, 1, (0, 1, 5), (0, 0, -1), 4.0),  # cylinder from outside: the near wall z = 1
        (1, 1, (0, 3, 0), (1, -2, 0), math.sqrt(5)),  # in through the open top, inside wall
        (1, 1, (0, 2.5, 5), (0, 0, -1), math.inf),  # above the truncated top: no caps
        (1, 1, (1, 1, 5), (0, 0, -1), 5.0),  # grazing the cylinder at x = 1: the double root
        (1, 1, (0, 1, 0), (0, 1, 0), math.inf),  # along the axis: never meets the wall
        (1, 0, (0, 1, 5), (0, 0, -1), 4.5),  # cone, radius 0.5 at height 1
        (1, 0, (0.5, 1, 5), (0, 0, -1), 5.0),  # tangent to the cone's circle at height 1
        (1, 0.5, (0, -1, 0), (0, 1, 0), math.inf),  # along the axis of the truncated cone
    ],
)
def test_cone_cases(r0, r1, o, d, expected):
    """Closed forms of the line/cone quadratic; 1e-12: float64 rounding of O(10) numbers (the
    double roots come out exact because their discriminant is exactly 0 here)."""
    np.testing.assert_allclose(cone_t(r0, r1, o, d), expected, rtol=0, atol=1e-12)


def test_cone_normal():
    """Radius 1 → 0 over height 2: at (0, 1, 0.5) the outward normal is normalize(0, 0.5, 1)
    (radial part tilted by the slope −0.5); 1e-15: a few roundings of unit numbers."""
    n = cone.normal(rows((0.0, 0, 0)), rows((0.0, 1, 0)), np.array([-0.5]), np.array([1.0]),
                    rows((0.0, 1, 0.5)))  # fmt: skip
    np.testing.assert_allclose(n, unit([[0, 0.5, 1]]), rtol=0, atol=1e-15)


# -- polygon: the crossing test -----------------------------------------------------------------

C_SHAPE = [(0, 0), (3, 0), (3, 1), (1, 1), (1, 2), (3, 2), (3, 3), (0, 3)]  # notch x > 1, 1 < y < 2
CHEVRON = [(0, 0), (2, 1), (4, 0), (2, 3)]  # reflex vertex (2, 1)


def poly_t(verts2d, points, z0=1.0, reverse=False):
    """t of rays from (x, y, z0) along ∓z (toward z = 0) onto the polygon in z = 0."""
    v = np.array([(x, y, 0.0) for x, y in verts2d])
    polys = Polygons.build([v[::-1] if reverse else v])
    o = np.array([(x, y, z0) for x, y in points], dtype=np.float64)
    d = np.tile([0.0, 0.0, -np.sign(z0)], (len(o), 1))
    return polys.intersect(np.zeros(len(o), np.int64), o, d)


@pytest.mark.parametrize(
    ("shape", "point", "inside"),
    [
        (C_SHAPE, (2, 1.5), False),  # in the notch
        (C_SHAPE, (2, 0.5), True),  # lower arm
        (C_SHAPE, (2, 2.5), True),  # upper arm
        (C_SHAPE, (0.5, 1.5), True),  # spine: the +u' ray crosses the notch's two edges too
        (C_SHAPE, (0.5, 1.0), True),  # +u' ray through vertex (1, 1), then along an edge
        (C_SHAPE, (-1, 1.0), False),  # on the line of edge (1,1)-(3,1), outside
        (C_SHAPE, (-1, 2.0), False),  # on the line of edge (1,2)-(3,2), outside
        (C_SHAPE, (-1, 3.0), False),  # on the line of the top edge, outside
        (C_SHAPE, (4, 1.0), False),  # on that line beyond the polygon
        (CHEVRON, (1, 1), True),  # +u' ray touches the reflex vertex (both edges below it)
        (CHEVRON, (3, 1), True),  # right of the reflex vertex
        (CHEVRON, (2, 0.5), False),  # under the reflex vertex, in the notch
        (CHEVRON, (-1, 3), False),  # +u' ray through the apex (2, 3) only
        (CHEVRON, (2, 3.5), False),  # above the apex
    ],
)
def test_polygon_crossing(shape, point, inside):
    """Rays from z = 1 straight down: t = 1 exactly when inside, inf outside."""
    np.testing.assert_array_equal(poly_t(shape, [point]), [1.0 if inside else np.inf])


def test_polygon_seen_from_behind():
    """Normal +z (counter-clockwise) hit from below, and clockwise (normal −z) hit from above:
    the crossing test ignores the side. Exact: t = |z0| / 1."""
    pts = [(2, 0.5), (2, 1.5), (0.5, 2.5)]
    np.testing.assert_array_equal(poly_t(C_SHAPE, pts, z0=-2.0), [2.0, np.inf, 2.0])
    np.testing.assert_array_equal(poly_t(C_SHAPE, pts, z0=2.0, reverse=True), [2.0, np.inf, 2.0])


def test_exact_triangle_test_t_and_barycentrics():
    """Möller–Trumbore in float64 (used for a polygon's coplanar partners): the corners of
    (0,0,0), (2,0,0), (0,2,0) hit straight down at (0.5, 1, ·) give t = 3 and u = 0.25, v = 0.5
    (weights of corners 1 and 2, Embree's convention); outside, parallel and behind miss."""
    corners = np.tile([[[0.0, 0, 0], [2, 0, 0], [0, 2, 0]]], (4, 1, 1))
    o = np.array([[0.5, 1, 3], [1.5, 1.5, 3], [0.5, 0.5, 1], [0.5, 0.5, -1]])
    d = np.array([[0.0, 0, -1], [0, 0, -1], [1, 0, 0], [0, 0, -1]])
    t, u, v = triangle.intersect(corners, o, d)
    np.testing.assert_array_equal(t, [3.0, np.inf, np.inf, np.inf])
    assert (u[0], v[0]) == (0.25, 0.5)


# -- barycentric normal interpolation -----------------------------------------------------------

TRI = np.array([[0, 0, 0], [2, 0, 0], [0.5, 1.5, 0]])
TRI_N = unit([[0, 0, 1], [1, 0, 1], [0, 1, 2]])


def test_barycentric_shading_normal():
    """At barycentrics (a, b, c) the shading normal is normalize(a·n0 + b·n1 + c·n2); at a vertex
    it is that vertex's normal. 1e-6: Embree returns (u, v) = (b, c) in float32 (~1e-7 absolute
    here), the rest is float64."""
    doc = one_scene(
        [{"type": "triangles", "vertices": TRI.tolist(), "faces": [[0, 1, 2]],
          "normals": TRI_N.tolist(), "material": "m"}],
        {"m": {}},
    )  # fmt: skip
    world = World(load_scene(doc))
    bary = np.array([[0.5, 0.2, 0.3], [0.1, 0.1, 0.8], [0.7, 0.25, 0.05], [0, 1, 0], [0, 0, 1]])
    p = bary @ TRI
    o = world.to_local(p + [0, 0, 1])
    d = np.tile([0.0, 0, -1], (len(p), 1))
    h = world.hits.closest(o, d, np.full(len(p), -1))
    np.testing.assert_array_equal(h.kind, TRIANGLE)
    s = surfaces(world.prims, h, np.arange(len(p)), o, d)
    np.testing.assert_allclose(world.to_world(s.p), p, rtol=0, atol=1e-12)
    np.testing.assert_allclose(s.ns, unit(bary @ TRI_N), rtol=0, atol=1e-6)
    np.testing.assert_allclose(s.ns[-2:], TRI_N[1:], rtol=0, atol=1e-6)  # the vertices 1 and 2
    np.testing.assert_array_equal(s.ng, np.tile([0.0, 0, 1], (len(p), 1)))  # flat, unaffected


# -- reflection and refraction ------------------------------------------------------------------


def test_reflect_45_degrees():
    """D − 2(N·D)N of (1, −1, 0)/√2 on the floor is (1, 1, 0)/√2, bit for bit."""
    d = unit([[1.0, -1.0, 0.0]])
    np.testing.assert_array_equal(reflect(d, rows((0.0, 1, 0))), unit([[1.0, 1.0, 0.0]]))


def test_snell_30_degrees_into_glass():
    """sin θt = sin 30° / 1.5; 1e-12: a sqrt and a few products of unit numbers."""
    a = math.radians(30)
    t, tir = refract(rows((math.sin(a), 0, -math.cos(a))), rows((0.0, 0, 1)), np.array([1 / 1.5]))
    assert not tir[0]
    np.testing.assert_allclose(np.linalg.norm(t), 1.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(t[0], [math.sin(a) / 1.5, 0, -math.sqrt(1 - (0.5 / 1.5) ** 2)],
                               rtol=0, atol=1e-12)  # fmt: skip


def test_total_internal_reflection_at_the_critical_angle():
    """Leaving glass (eta = 1.5): 1e-6 rad under asin(1/1.5) refracts (grazing, sin θt just
    under 1), 1e-6 rad over is TIR and the direction is reflect(d, n) exactly."""
    crit = math.asin(1 / 1.5)
    n = rows((0.0, 0, 1))
    angles = np.array([crit - 1e-6, crit + 1e-6])
    d = np.stack([np.sin(angles), np.zeros(2), -np.cos(angles)], axis=1)
    t, tir = refract(d, np.repeat(n, 2, 0), np.full(2, 1.5))
    np.testing.assert_array_equal(tir, [False, True])
    np.testing.assert_allclose(t[0, 0], 1.5 * math.sin(angles[0]), rtol=0, atol=1e-12)
    assert t[0, 2] < 0  # goes on through the face
    np.testing.assert_array_equal(t[1], reflect(d[1:], n)[0])


# -- local illumination of a lit diffuse sphere, pixel by pixel ---------------------------------

W, H = 41, 31
RC, CC = H // 2, W // 2
EYE, CENTER, LIGHT = np.array([0.0, 0, 5]), np.array([0.0, 0, 0]), np.array([2.0, 3, 6])
COLOR, LIGHT_COLOR, BG = np.array([1, 0.5, 0.25]), np.array([1, 0.9, 0.7]), [0.05, 0.05, 0.1]


def hand_pixel(r, c, ka, kd, ks, shininess):
    """Spec camera, ray/sphere, N, L and Phong, written out in float64 without the tracer."""
    hh = math.tan(math.radians(40) / 2)
    ww = hh * W / H
    u, v, n = np.eye(3)  # eye (0, 0, 5) looking at the origin, up +y
    d = unit((-ww + 2 * ww * (c + 0.5) / W) * u + (hh - 2 * hh * (r + 0.5) / H) * v - n)
    oc = EYE - CENTER
    b = oc @ d
    disc = b * b - (oc @ oc - 1.0)
    if disc < 0:
        return None, np.array(BG)
    p = EYE + (-b - math.sqrt(disc)) * d
    nn = p - CENTER
    ll = unit(LIGHT - p)
    ndl = nn @ ll
    out = ka * COLOR  # white ambient
    if ndl > 0:
        rr = 2 * ndl * nn - ll
        out = out + (kd * COLOR * ndl + ks * max(0.0, -(rr @ d)) ** shininess) * LIGHT_COLOR
    return ndl, out


@pytest.mark.parametrize(("ks", "shininess"), [(0.0, 32.0), (0.5, 20.0)])
def test_lit_sphere_pixels_match_closed_form(ks, shininess):
    """The pixels below, rendered one at a time, against the closed form: 1e-6 (float32 output)."""
    mat = {"color": COLOR.tolist(), "ka": 0.1, "kd": 0.8, "ks": ks, "shininess": shininess}
    doc = one_scene(
        [{"type": "sphere", "center": CENTER.tolist(), "radius": 1, "material": "m"}],
        {"m": mat},
        lights=[{"type": "point", "position": LIGHT.tolist(), "color": LIGHT_COLOR.tolist()}],
        width=W,
        height=H,
    )
    world = World(load_scene(doc))
    pixels = [(RC, CC), (RC - 2, CC + 2), (RC + 3, CC - 4), (RC, CC + 7), (RC + 6, CC - 5)]
    ndls = []
    for r, c in pixels:
        ndl, expected = hand_pixel(r, c, 0.1, 0.8, ks, shininess)
        ndls.append(ndl)
        got = render_tile(world, (c, r, c + 1, r + 1))[0, 0]
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-6, err_msg=f"pixel {r, c}")
    assert None not in ndls and ndls[-1] < 0 < min(ndls[:-1])  # the last one is unlit
    if ks:  # the highlight pixel's specular term is large enough to be checked
        assert hand_pixel(RC - 2, CC + 2, 0, 0, ks, shininess)[1].min() > 0.1
    # a pixel that misses shows the background, as float32, exactly
    assert hand_pixel(0, 0, 0.1, 0.8, ks, shininess)[0] is None
    np.testing.assert_array_equal(render_tile(world, (0, 0, 1, 1))[0, 0], np.float32(BG))


# -- the checker rule ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("y", "x", "z", "odd"),
    [
        (0.1, 0.25, 0.25, False),  # cells (0, 0, 0)
        (0.1, 0.75, 0.25, True),  # (1, 0, 0)
        (0.1, -0.25, 0.25, True),  # (−1, 0, 0): truncation would say (0, 0, 0), even
        (0.1, -0.75, 0.25, False),  # (−2, 0, 0): truncation would say (−1, 0, 0), odd
        (0.1, -0.25, -0.25, False),  # (−1, 0, −1)
        (0.1, -1.25, -0.25, False),  # (−3, 0, −1)
        (-0.1, 0.25, 0.25, True),  # (0, −1, 0): the plane below y = 0 flips the pattern
        (-0.1, 0.75, 0.25, False),  # (1, −1, 0)
        (-0.1, -0.75, -0.75, True),  # (−2, −1, −2): truncation would say (−1, 0, −1), even
    ],
)
def test_checker_on_a_plane(y, x, z, odd):
    """floor(Px/s) + floor(Py/s) + floor(Pz/s) even → color, odd → checker.color (s = 0.5), at
    the point where a ray straight down meets the plane y = const. Exact: table look-ups."""
    floor = {"color": [0.9, 0.8, 0.7], "checker": {"color": [0.1, 0.2, 0.3], "size": 0.5}}
    doc = one_scene(
        [{"type": "plane", "point": [0, y, 0], "normal": [0, 1, 0], "material": "floor"}],
        {"floor": floor},
        camera={"eye": [0, 3, 3], "look_at": [0, 0, 0], "up": [0, 1, 0], "fov_y_deg": 40},
    )
    world = World(load_scene(doc))
    o, d = world.to_local(np.array([[x, 1.0, z]])), rows((0.0, -1, 0))
    h = world.hits.closest(o, d, np.array([-1]))
    assert h.kind[0] == PLANE
    s = surfaces(world.prims, h, np.array([0]), o, d)
    expected = floor["checker"]["color"] if odd else floor["color"]
    np.testing.assert_array_equal(surface_color(world, s.mat, s.p)[0], expected)


# -- recursion depth and ray counts -------------------------------------------------------------

MW, MH = 5, 3  # odd: the centre pixel looks straight down the z axis
MIRROR = {"color": [0.5, 0.25, 1.0], "ka": 0.2, "kd": 0.3, "kr": 0.5}


def mirrors(max_depth, kr=0.5):
    """The eye between two facing mirror planes z = ±1, light at the origin between them."""
    doc = one_scene(
        [{"type": "plane", "point": [0, 0, -1], "normal": [0, 0, 1], "material": "m"},
         {"type": "plane", "point": [0, 0, 1], "normal": [0, 0, -1], "material": "m"}],
        {"m": {**MIRROR, "kr": kr}},
        lights=[{"type": "point", "position": [0, 0, 0]}],
        camera={"eye": [0, 0, 0.5], "look_at": [0, 0, -1], "up": [0, 1, 0], "fov_y_deg": 40},
        width=MW, height=MH, max_depth=max_depth,
    )  # fmt: skip
    return World(load_scene(doc))


@pytest.mark.parametrize("depth", [0, 1, 2, 3])
def test_mirror_between_mirrors(depth):
    """Every ray hits a mirror and every hit sees the light (N·L > 0), so per pixel: one eye ray,
    depth reflected rays, depth + 1 shadow rays. The centre pixel bounces along the axis, where
    N·L = 1: local = (ka + kd)·C and the pixel is local·Σ kr^k, k ≤ depth (depth 0: local only);
    1e-6: float32 output."""
    stats = dict.fromkeys(("eye", "shadow", "reflected", "refracted"), 0)
    img = render_tile(mirrors(depth), (0, 0, MW, MH), stats)
    n = MW * MH
    assert stats == {"eye": n, "shadow": n * (depth + 1), "reflected": n * depth, "refracted": 0}
    local = (MIRROR["ka"] + MIRROR["kd"]) * np.array(MIRROR["color"])
    expected = local * sum(0.5**k for k in range(depth + 1))
    np.testing.assert_allclose(img[MH // 2, MW // 2], expected, rtol=0, atol=1e-6)


def test_kr_zero_spawns_no_reflected_rays():
    stats = dict.fromkeys(("eye", "shadow", "reflected", "refracted"), 0)
    render_tile(mirrors(3, kr=0.0), (0, 0, MW, MH), stats)
    assert stats == {"eye": MW * MH, "shadow": MW * MH, "reflected": 0, "refracted": 0}


@pytest.mark.parametrize(("light_z", "shadow_rays"), [(-2.0, 0), (0.0, MW * MH)])
def test_light_behind_the_surface_costs_no_shadow_ray(light_z, shadow_rays):
    """One diffuse plane z = −1 seen by every pixel; a light behind it (N·L < 0 everywhere)
    casts no shadow ray and leaves ka·C·ambient (1e-7: float32 rounding of values below 1)."""
    doc = one_scene(
        [{"type": "plane", "point": [0, 0, -1], "normal": [0, 0, 1], "material": "m"}],
        {"m": {"color": [0.5, 0.25, 1.0], "ka": 0.2, "kd": 0.7}},
        lights=[{"type": "point", "position": [0, 0, light_z]}],
        camera={"eye": [0, 0, 0.5], "look_at": [0, 0, -1], "up": [0, 1, 0], "fov_y_deg": 40},
        width=MW, height=MH,
    )  # fmt: skip
    stats = dict.fromkeys(("eye", "shadow", "reflected", "refracted"), 0)
    img = render_tile(World(load_scene(doc)), (0, 0, MW, MH), stats)
    assert stats["shadow"] == shadow_rays and stats["eye"] == MW * MH
    ambient_only = np.allclose(img, 0.2 * np.array([0.5, 0.25, 1.0]), rtol=0, atol=1e-7)
    assert ambient_only == (shadow_rays == 0)
