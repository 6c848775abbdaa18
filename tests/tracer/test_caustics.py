"""Caustics (scene-v1 "Extensions: light beyond Whitted", ``caustics``) against closed forms.

The photon map's estimate at a point is the mean of the caustic light over the disc of radius r
around it (tracer/photon_map.py). The references below are that same disc mean of the closed
form (a fine polar quadrature), so what the tolerances bound is the photon noise alone; the bias
of the disc against the point value is measured separately (docs/accuracy.md).
"""

from __future__ import annotations

import numpy as np
import pytest

from tracer.caustics import build
from tracer.identity import canonical_json
from tracer.loading import load_scene
from tracer.parallel import render_parallel
from tracer.photon_map import PhotonMap
from tracer.render import render_image
from tracer.scene import SceneError
from tracer.world import World

COLOUR = np.array([1.0, 0.5, 0.25])
UP = np.array([0.0, 1.0, 0.0])


def doc(objects, materials, lights, caustics, eye=(0, 4, 4), look=(0, 0, 0), size=16,
        max_depth=3, seed=0, fov=60, up=(0, 1, 0)):  # fmt: skip
    d = {
        "format": "rayfarm/scene@1",
        "camera": {"eye": list(eye), "look_at": list(look), "up": list(up), "fov_y_deg": fov},
        "image": {"width": size, "height": size, "max_depth": max_depth, "seed": seed},
        "background": [0, 0, 0], "ambient": [0, 0, 0], "lights": lights,
        "materials": materials, "objects": objects,
    }  # fmt: skip
    if caustics is not None:
        d["caustics"] = caustics
    return d


def quad(y, x0, x1, z0, z1, material, up=False):
    """A horizontal rectangle; its winding normal points down (−y), or up with `up` (which side
    a ray enters glass from follows it: scene-v1's Recursion)."""
    v = [[x0, y, z0], [x1, y, z0], [x1, y, z1], [x0, y, z1]]
    return {"type": "polygon", "material": material, "vertices": v[::-1] if up else v}


def disc_mean(f, centres, r, n=64):
    """The mean of f (points (m, 3) → (m,)) over the horizontal discs of radius r around
    `centres` (k, 3): a polar midpoint rule of n × n points (equal-area rings)."""
    rho = r * np.sqrt((np.arange(n) + 0.5) / n)
    phi = 2 * np.pi * (np.arange(n) + 0.5) / n
    off = np.stack([np.outer(rho, np.cos(phi)).ravel(), np.zeros(n * n),
                    np.outer(rho, np.sin(phi)).ravel()], 1)  # fmt: skip
    return np.array([f(c + off).mean() for c in centres])


def estimate(world, points):
    """The map's E (k, 3) at world-space floor points (k, 3), on the floor's upper side."""
    n = np.broadcast_to(UP, points.shape).copy()
    return world.caustics_lookup.irradiance(world.to_local(points), n)


# -- a flat mirror: a point light of colour kr·colour at the light's mirror image ---------------
# The light sits below the floor's plane (y = -0.5, beside the floor): the floor's upper side
# gets no direct light at all. A mirror facing down at y = 1 puts the light's image at
# (3, 2.5, 0); rays from it through the mirror (x in [0, 2.4]) reach the floor at x in [-2, 1.9].
KR = 0.8
IMAGE = np.array([3.0, 2.5, 0.0])
MIRROR_POINTS = np.array([[x, 0.0, z] for x in (-1.5, -0.75, 0.0, 0.75, 1.4)
                          for z in (-0.4, 0.0, 0.5)])  # fmt: skip


def mirror_doc(photons, radius=0.1, seed=0, kr=KR, **kw):
    return doc([quad(0, -2, 1.9, -2, 2, "floor"), quad(1, 0, 2.4, -1, 1, "mirror")],
               {"floor": {"kd": 0.8, "ka": 0, "color": [0.5, 1, 1]},
                "mirror": {"kd": 0, "ka": 0, "kr": kr}},
               [{"type": "point", "position": [3, -0.5, 0], "color": COLOUR.tolist()}],
               {"photons": photons, "radius": radius}, seed=seed, **kw)  # fmt: skip


def image_light(points, kr=KR):
    """kr × cos θ of the mirror image light (no fall-off), where its ray crosses the mirror."""
    v = IMAGE - points
    cos = v[:, 1] / np.linalg.norm(v, axis=1)
    s = (1.0 - points[:, 1]) / v[:, 1]  # where the ray crosses y = 1
    x, z = points[:, 0] + s * v[:, 0], points[:, 2] + s * v[:, 2]
    inside = (x >= 0) & (x <= 2.4) & (z >= -1) & (z <= 1)
    return np.where(inside, kr * cos, 0.0)


def mirror_error(photons, seed=0, kr=KR):
    world = World(load_scene(mirror_doc(photons, seed=seed, kr=kr)))
    ref = disc_mean(lambda q: image_light(q, kr), MIRROR_POINTS, 0.1)
    e = estimate(world, MIRROR_POINTS)
    np.testing.assert_allclose(e / COLOUR, np.repeat(e[:, :1], 3, axis=1), rtol=1e-12)
    return e[:, 0] / ref - 1.0  # signed


def test_mirror_is_a_point_light_at_the_image():
    """Disc means (r = 0.1) of kr·cos θ at 15 points inside the outline, at N, 4N and 16N photons
    shot. Measured (max / RMS relative error, seeds 0, 1, 2): N = 20k: 0.159 / 0.080, 0.144 /
    0.051, 0.165 / 0.075; 80k: 0.086 / 0.034, 0.087 / 0.033, 0.056 / 0.033; 320k: 0.021 / 0.008,
    0.037 / 0.012, 0.034 / 0.010: noise (about 18 photons per disc at N), falling about as 1/√N
    or faster (the directions are stratified). Held: max below 0.25, 0.12, 0.05, and the RMS
    error at least 1.5× smaller at each 4× (seed 0: 2.3× and 4.2×). The colour is exactly the
    light's (every photon carries colour × a scalar)."""
    errs = [mirror_error(n) for n in (20_000, 80_000, 320_000)]
    for err, tol in zip(errs, (0.25, 0.12, 0.05), strict=True):
        assert np.abs(err).max() < tol
    rms = [np.sqrt((e**2).mean()) for e in errs]
    assert rms[1] < rms[0] / 1.5 and rms[2] < rms[1] / 1.5


def test_weak_mirror_by_russian_roulette():
    """kr = 0.1 is below tracer/caustics.py's ROULETTE (0.25): 40 % of the photons go on, each
    at 0.25. Unbiased but noisier (the survivors are random, not stratified). Measured (seed 0)
    RMS / mean relative error 0.198 / −0.036 at 80k, 0.114 / −0.035 at 320k, 0.036 / −0.009 at
    1.28M photons shot. Held at 1.28M: RMS below 0.06, |mean| below 0.03."""
    err = mirror_error(1_280_000, kr=0.1)
    assert np.sqrt((err**2).mean()) < 0.06 and abs(err.mean()) < 0.03


def test_mirror_outline_and_render():
    """Beyond the mirror's outline (farther than r from it) the floor gets no photon; the
    rendered floor inside it is kd·C·E (the light itself cannot reach the floor's upper side, and
    ambient is 0)."""
    world = World(load_scene(mirror_doc(20_000)))
    outside = np.array([[-1.0, 0.0, 1.8], [0.0, 0.0, -1.9], [1.0, 0.0, 1.85]])
    assert not image_light(outside).any()
    assert not estimate(world, outside).any()
    top = World(load_scene(mirror_doc(20_000, eye=(0, 0.5, 0), look=(0, 0, 0), fov=90,
                                      size=9, up=(0, 0, -1))))  # fmt: skip
    img = render_image(top, 64)
    assert img.max() > 0.0
    centre = estimate(top, np.array([[0.0, 0.0, 0.0]]))[0]  # the middle pixel looks at (0,0,0)
    np.testing.assert_allclose(img[4, 4], 0.8 * np.array([0.5, 1, 1]) * centre, rtol=1e-6)


# -- a glass slab: the light shifted sideways, no fall-off ---------------------------------------
# Two parallel faces (y = 1.2 and 0.9, kt = 0.9, ior 1.5, no kr) between the light at (0, 3, 0)
# and the floor y = 0. A ray leaving the light at angle θ from the vertical leaves the slab
# parallel to itself, shifted: it meets the floor at ρ(θ) = (1.8 + 0.9)·tan θ + 0.3·tan θ_t,
# sin θ_t = sin θ / 1.5. The contract: kt²·colour·cos θ there (J = 1).
KT, IOR = 0.9, 1.5


def slab_doc(photons, radius=0.1):
    return doc([quad(0, -4, 4, -4, 4, "floor"), quad(1.2, -2, 2, -2, 2, "glass", up=True),
                quad(0.9, -2, 2, -2, 2, "glass")],
               {"floor": {"kd": 0.8, "ka": 0}, "glass": {"kd": 0, "ka": 0, "kt": KT, "ior": IOR}},
               [{"type": "point", "position": [0, 3, 0], "color": COLOUR.tolist()}],
               {"photons": photons, "radius": radius})  # fmt: skip


def shifted_light(points):
    rho = np.hypot(points[:, 0], points[:, 2])
    lo, hi = np.zeros(len(rho)), np.full(len(rho), np.pi / 2 - 1e-9)
    for _ in range(80):  # bisection: ρ(θ) is increasing
        th = (lo + hi) / 2
        r = 2.7 * np.tan(th) + 0.3 * np.tan(np.arcsin(np.sin(th) / IOR))
        lo, hi = np.where(r < rho, th, lo), np.where(r < rho, hi, th)
    return KT * KT * np.cos((lo + hi) / 2)


def test_slab_is_the_shifted_light():
    """Disc means (r = 0.1) at 12 points under the slab (at most 1.5 from the axis: the rays
    there cross the slab well inside its outline). Measured max / RMS / mean relative error:
    25k photons shot 0.289 / 0.121 / +0.025, 100k 0.098 / 0.045 / −0.011, 400k 0.023 / 0.013
    / −0.001: noise falling with N and no bias left. Held at 100k and 400k: max below 0.15 and
    0.05 (about 1.5× and 2× the measured)."""
    pts = np.array([[x, 0.0, z] for x in (-1.2, -0.4, 0.3, 1.0) for z in (-0.5, 0.0, 0.6)])
    ref = disc_mean(shifted_light, pts, 0.1)
    for photons, tol in ((100_000, 0.15), (400_000, 0.05)):
        e = estimate(World(load_scene(slab_doc(photons))), pts)[:, 0]
        assert np.abs(e / ref - 1.0).max() < tol


# -- a glass sphere's focus against brute-force light tracing ------------------------------------
# The light on the axis of a glass ball (centre (0, 1.5, 0), radius 0.5, kt = 0.9, no kr) above
# the floor: the caustic is round. The brute force traces 2 million rays in the meridional plane
# in closed form (Snell's law at the circle, no Embree, no photon map) with the contract's J =
# G_flat / G: G_flat, the tube the same path would have with flat faces (sagittal and tangential
# widths carried across two planes: W_s grows by t, t/n, t; W_t is scaled by cos θ_t / cos θ_i
# and its spread by η cos θ_i / cos θ_t at each face), and G the true one (the histogram of where
# the rays land). Each ray of solid angle dω carries kt²·colour·dω·G_flat; annuli of width
# 1/2000 give E(ρ), which disc_mean averages over the map's disc.
SPHERE_C, SPHERE_R, LIGHT_Y = np.array([0.0, 1.5]), 0.5, 4.0


def sphere_doc(photons, radius=0.05, floor=0.0):
    return doc([quad(floor, -3, 3, -3, 3, "floor"),
                {"type": "sphere", "center": [0, 1.5, 0], "radius": SPHERE_R, "material": "glass"}],
               {"floor": {"kd": 0.8, "ka": 0}, "glass": {"kd": 0, "ka": 0, "kt": KT, "ior": IOR}},
               [{"type": "point", "position": [0, LIGHT_Y, 0], "color": COLOUR.tolist()}],
               {"photons": photons, "radius": radius})  # fmt: skip


def _circle(o, d):
    """The two hits t (near, far) of rays o + t·d (2-d) with the ball's circle."""
    oc = o - SPHERE_C
    b = (oc * d).sum(axis=1)
    c = (oc * oc).sum(axis=1) - SPHERE_R**2
    q = np.sqrt(np.maximum(b * b - c, 0.0))
    return -b - q, -b + q


def _refract2(d, n, eta):
    cosi = -(d * n).sum(axis=1)
    cost = np.sqrt(1.0 - eta * eta * (1.0 - cosi * cosi))
    return eta * d + (eta * cosi - cost)[:, None] * n, cosi, cost


def sphere_profile(floor=0.0, rays=2_000_000, width=5e-4, rho_max=1.5):
    """E(ρ) / colour on the floor (annulus centres, values): the brute force above."""
    sin_max = SPHERE_R / (LIGHT_Y - SPHERE_C[1])
    cos_max = np.sqrt(1.0 - sin_max * sin_max)
    cos_a = 1.0 - (np.arange(rays) + 0.5) / rays * (1.0 - cos_max)
    sin_a = np.sqrt(1.0 - cos_a * cos_a)
    d = np.stack([sin_a, -cos_a], 1)
    o = np.broadcast_to([0.0, LIGHT_Y], d.shape)
    t1, _ = _circle(o, d)
    p1 = o + t1[:, None] * d
    n1 = (p1 - SPHERE_C) / SPHERE_R
    d2, ci1, ct1 = _refract2(d, n1, 1.0 / IOR)
    _, t2 = _circle(p1, d2)
    p2 = p1 + t2[:, None] * d2
    n2 = -(p2 - SPHERE_C) / SPHERE_R  # facing the ray, from inside
    d3, ci2, ct2 = _refract2(d2, n2, IOR)
    t3 = (floor - p2[:, 1]) / d3[:, 1]
    rho = p2[:, 0] + t3 * d3[:, 0]
    ws = t1 + t2 / IOR + t3
    wt, s = t1 * ct1 / ci1, (1.0 / IOR) * ci1 / ct1
    wt = wt + s * t2
    wt, s = wt * ct2 / ci2, s * IOR * ci2 / ct2
    wt = wt + s * t3
    power = KT * KT * (2 * np.pi * (1.0 - cos_max) / rays) * np.abs(ws * wt)
    edges = np.arange(0.0, rho_max + width, width)
    got = np.bincount(np.digitize(np.abs(rho), edges) - 1, power, minlength=len(edges))
    area = np.pi * (edges[1:] ** 2 - edges[:-1] ** 2)
    return (edges[1:] + edges[:-1]) / 2, got[: len(area)] / area


def test_sphere_focus_against_brute_force():
    """Disc means (r = 0.05) at 6 points from the focus (E ≈ 9.1, J ≈ 11) out to ρ = 0.5 (E ≈
    0.33, beyond the ball's shadow), 200k photons shot. Measured max relative error 0.0023 (the
    brute force's own histogram error, width 5e-4 against r = 0.05, is below 1e-4). Held: 0.02,
    and the focus at least 8× brighter than kt²·cos θ (J > 8)."""
    centres, values = sphere_profile()
    pts = np.array([[x, 0.0, z] for x, z in ((0.0, 0.0), (0.1, 0.0), (0.0, -0.2), (0.3, 0.1),
                                            (-0.25, -0.3), (0.5, 0.0))])  # fmt: skip

    def f(q):
        return np.interp(np.hypot(q[:, 0], q[:, 2]), centres, values)

    ref = disc_mean(f, pts, 0.05)
    world = World(load_scene(sphere_doc(200_000)))
    e = estimate(world, pts)[:, 0]
    assert np.abs(e / ref - 1.0).max() < 0.02
    assert e[0] > 8 * KT * KT


# -- only where needed ----------------------------------------------------------------------------
def ball_doc(photons=2_000, material="mirror", caustics=True, **kw):
    """A small ball far from the light over a floor (lit directly too)."""
    return doc([quad(0, -3, 3, -3, 3, "floor", up=True),
                {"type": "sphere", "center": [0.5, 0.6, 0], "radius": 0.1, "material": material}],
               {"floor": {"kd": 0.8, "ka": 0.1, "checker": {"color": [0.2, 0.2, 0.2], "size": 0.5}},
                "mirror": {"kd": 0.1, "ka": 0, "ks": 0.5, "kr": 0.8},
                "glass": {"kd": 0, "ka": 0, "ks": 0.5, "kr": 0.1, "kt": 0.9, "ior": 1.5},
                "matte": {"kd": 0.7}},
               [{"type": "point", "position": [-2, 3, 1], "color": [1, 1, 1]},
                {"type": "point", "position": [2, 2, -1], "color": [0.5, 0.6, 0.7]}],
               {"photons": photons, "radius": 0.05} if caustics else None, size=24,
               **kw)  # fmt: skip


def test_photons_are_aimed_at_the_specular_objects():
    """Every photon shot meets the ball (its bounding sphere is the ball itself), which covers
    3e-4 of the sphere of directions seen from either light: the second generation is exactly
    as many rays as the first."""
    world = World(load_scene(ball_doc()))
    pm = world.photon_map
    assert int(pm.emitted) >= 1_990 and int(pm.rays) == 2 * int(pm.emitted)
    assert len(pm) > 0 and float(pm.seconds) > 0.0
    assert world.caustics_counters["embree_rays"] == int(pm.rays)  # kept out of the tiles'
    assert world.hits.counters.embree_rays == 0


@pytest.mark.parametrize("case", ["matte", "no_lights", "hidden"])
def test_no_reachable_specular_surface_no_photons(case):
    """Without a specular material (or a light) nothing is traced; a mirror ball inside a closed
    diffuse box the lights are outside of gets its photons aimed at it, all stopped by the box
    (the first generation, stored nowhere). Either way the map is empty and the image is
    bit-identical to the scene's without ``caustics`` (the C depth loop renders it)."""
    kw = {"material": "matte"} if case == "matte" else {}
    with_c, without = ball_doc(**kw), ball_doc(caustics=False, **kw)
    for d in (with_c, without):
        if case == "no_lights":
            d["lights"] = []
        if case == "hidden":  # a closed box of 6 diffuse faces around the ball
            lo, hi = [0.3, 0.4, -0.2], [0.7, 0.8, 0.2]
            d["objects"] += [{"type": "triangles", "material": "matte",
                              "vertices": [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                                           for z in (lo[2], hi[2])],
                              "faces": [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5],
                                        [0, 5, 1], [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4],
                                        [1, 5, 7], [1, 7, 3]]}]  # fmt: skip
    world = World(load_scene(with_c))
    assert len(world.photon_map) == 0 and not world.extended
    assert (int(world.photon_map.rays) == 0) == (case != "hidden")
    np.testing.assert_array_equal(render_image(world, 64),
                                  render_image(World(load_scene(without)), 64))  # fmt: skip


# -- the image is a pure function of the document -------------------------------------------------
@pytest.mark.parametrize("material", ["mirror", "glass"])
def test_whatever_the_tiling(material):
    d = ball_doc(20_000, material)
    world = World(load_scene(d))
    assert world.extended and len(world.photon_map) > 0
    img = render_image(world, 7)
    np.testing.assert_array_equal(img, render_image(world, 64))
    par, _ = render_parallel(load_scene(d), tile_size=16, workers=2)
    np.testing.assert_array_equal(img, par)
    plain = render_image(World(load_scene(ball_doc(20_000, material, caustics=False))), 64)
    assert (img >= plain).all() and (img > plain).any()  # the caustic only adds light


def test_map_is_plain_data_and_deterministic():
    world = World(load_scene(ball_doc(5_000, "glass")))
    pm = world.photon_map
    data = pm.to_bytes()
    back = PhotonMap.from_bytes(data)
    for name, arr in pm.as_dict().items():
        np.testing.assert_array_equal(getattr(back, name), arr)
    again = build(World(load_scene(ball_doc(5_000, "glass")), caustics=back))
    np.testing.assert_array_equal(again.power, pm.power)
    np.testing.assert_array_equal(again.position, pm.position)
    shipped = World(load_scene(ball_doc(5_000, "glass")), caustics=back)
    assert shipped.caustics_counters is None  # nothing traced: the map was given
    np.testing.assert_array_equal(render_image(shipped, 16), render_image(world, 16))
    other = World(load_scene(ball_doc(5_000, "glass", seed=1))).photon_map
    assert not np.array_equal(other.power, pm.power)  # directions drawn from image.seed
    with pytest.raises(ValueError, match="no caustics block"):
        World(load_scene(ball_doc(caustics=False))).attach_caustics(pm)


# -- the scene model -------------------------------------------------------------------------------
def test_defaults_leave_the_canonical_form_alone():
    plain = canonical_json(load_scene(ball_doc(caustics=False)))
    assert b"caustics" not in plain
    d = ball_doc()
    d["caustics"] = {"photons": 1000}
    assert b'"caustics":{"photons":1000}' in canonical_json(load_scene(d))
    d["caustics"] = {}
    assert b'"caustics":{"photons":100000}' in canonical_json(load_scene(d))


@pytest.mark.parametrize("bad,loc", [
    ({"photons": 0}, "caustics.photons"),
    ({"radius": 0}, "caustics.radius"),
    ({"radius": -1.0}, "caustics.radius"),
    ({"count": 3}, "caustics.count"),
])  # fmt: skip
def test_caustics_block_is_checked(bad, loc):
    d = ball_doc()
    d["caustics"] = bad
    with pytest.raises(SceneError) as err:
        load_scene(d)
    assert loc in str(err.value)
