"""Emission and radiosity (scene-v1 "Extensions: light beyond Whitted") against closed forms.

Patch counts are kept to a few hundred so that each solve takes a fraction of a second.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tracer.identity import canonical_json
from tracer.loading import load_scene
from tracer.parallel import render_parallel
from tracer.radiosity import RadiositySolution, solve
from tracer.render import render_image
from tracer.scene import SceneError
from tracer.world import World

CUBE = [[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]
FACES = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]


def doc(objects, materials, radiosity=None, lights=(), eye=(0.1, 0.2, 0.3), look=(0, 0, -1),
        size=24, fov=120, ambient=(1, 1, 1), max_depth=0, seed=0):  # fmt: skip
    d = {
        "format": "rayfarm/scene@1",
        "camera": {"eye": list(eye), "look_at": list(look), "up": [0, 1, 0], "fov_y_deg": fov},
        "image": {"width": size, "height": size, "max_depth": max_depth, "seed": seed},
        "background": [0, 0, 0], "ambient": list(ambient), "lights": list(lights),
        "materials": materials, "objects": objects,
    }  # fmt: skip
    if radiosity is not None:
        d["radiosity"] = radiosity
    return d


def box(material="w", top=None):
    """The closed cube [-1, 1]^3 of six polygons (the top face, y = 1, of material `top`)."""
    return [{"type": "polygon", "vertices": [CUBE[i] for i in f],
             "material": top if (top and k == 3) else material}
            for k, f in enumerate(FACES)]  # fmt: skip


def truncated(e, rho, n):
    """E·(1 + ρ + ... + ρ^n): the furnace after n bounces."""
    return e * (1.0 - rho ** (n + 1)) / (1.0 - rho)


# -- the furnace ---------------------------------------------------------------------------------
# In a closed enclosure with no occluder every patch sees every other one whole, and the form
# factor from a point to a flat patch seen whole is exact (Lambert's contour integral): from any
# patch centre the other patches of a closed polyhedron add up to exactly 1 (the box's faces are
# tiled exactly; a sphere's patches are a geodesic polyhedron, closed and convex, its form factors
# taken from the flat triangles' centres). So the truncated series holds to rounding: the form
# factors are stored as float32 (6e-8 relative each, ≤ 6e-8 on a row's sum) and the pixels are
# float32 (6e-8); over n ≤ 60 bounces of a series of ratio 1/2 that stays below 1e-6 relative.
FURNACE_RTOL = 1e-6


@pytest.mark.parametrize("bounces", [0, 1, 3, 8])
def test_furnace_box_truncated_series(bounces):
    e, rho = 0.5, 0.5
    d = doc(box(), {"w": {"color": [rho] * 3, "kd": 1.0, "ka": 0.3, "emission": [e] * 3}},
            {"patch_size": 0.5, "bounces": bounces})  # fmt: skip
    img = render_image(World(load_scene(d)), 16)
    # ka·C·ambient (0.15 here) is dropped: radiosity stands for it
    np.testing.assert_allclose(img, truncated(e, rho, bounces), rtol=FURNACE_RTOL, atol=0)


def test_furnace_box_converges():
    """n → ∞: E / (1 − ρ); with 60 bounces the series' tail is ρ^61 / (1 − ρ) (ρ ≤ 0.75: 1e-8
    relative, within the tolerance)."""
    e = 0.25
    d = doc(box(), {"w": {"color": [0.25, 0.5, 0.75], "kd": 1.0,
                          "emission": [e] * 3}}, {"patch_size": 0.5, "bounces": 60})  # fmt: skip
    img = render_image(World(load_scene(d)), 16)
    albedo = np.array([0.25, 0.5, 0.75])
    np.testing.assert_allclose(img, np.broadcast_to(e / (1 - albedo), img.shape),
                               rtol=FURNACE_RTOL, atol=0)  # fmt: skip


@pytest.mark.parametrize("patch_size", [0.5, 0.25])
def test_furnace_sphere(patch_size):
    e, rho, n = 0.5, 0.6, 8
    d = doc([{"type": "sphere", "center": [0, 0, 0], "radius": 1, "material": "w"}],
            {"w": {"color": [rho] * 3, "kd": 1.0, "emission": [e] * 3}},
            {"patch_size": patch_size, "bounces": n})  # fmt: skip
    img = render_image(World(load_scene(d)), 16)
    np.testing.assert_allclose(img, truncated(e, rho, n), rtol=FURNACE_RTOL, atol=0)


# -- form factors ---------------------------------------------------------------------------------
def howell_parallel(a: float, b: float, c: float) -> float:
    """F between directly opposed parallel rectangles a × b at distance c (Howell's catalogue,
    configuration C-11)."""
    x, y = a / c, b / c
    rx, ry = math.sqrt(1 + x * x), math.sqrt(1 + y * y)
    return 2 / (math.pi * x * y) * (math.log(rx * ry / math.sqrt(1 + x * x + y * y))
                                    + x * ry * math.atan(x / ry) + y * rx * math.atan(y / rx)
                                    - x * math.atan(x) - y * math.atan(y))  # fmt: skip


def squares_form_factor(patch_size: float) -> float:
    """The solver's F from the upper unit square to the lower one at distance 1: the lower one
    emits 1 and reflects nothing, so after one bounce a patch's H is its form factor to it; the
    area-weighted mean over the upper square's patches is the patch-to-patch form factor."""

    def square(y):
        return [[0, y, 0], [1, y, 0], [1, y, 1], [0, y, 1]]

    d = doc([{"type": "polygon", "vertices": square(0), "material": "e"},
             {"type": "polygon", "vertices": square(1), "material": "r"}],
            {"e": {"kd": 0, "emission": [1, 1, 1]}, "r": {"color": [0.5] * 3, "kd": 1}},
            {"patch_size": patch_size, "bounces": 1},
            eye=(0.5, 0.5, 3), look=(0.5, 0.5, 0))  # fmt: skip
    sol = World(load_scene(d)).radiosity
    upper = np.flatnonzero(sol.centre[:, 1] > 0)
    h = sol.irradiance[upper].max(axis=1)[:, 0]  # the side facing the emitter
    return float((sol.area[upper] * h).sum() / sol.area[upper].sum())


def test_parallel_squares_form_factor():
    """From each patch centre the form factor to the other square is exact (no occluder); the
    area mean over the patches is the midpoint rule, whose error falls as s²: measured 1.14 % at
    s = 0.25 and 0.28 % at s = 0.125 (F = 0.19982 exactly). Held: below 0.5 % at 0.125, and at
    least 3x smaller than at 0.25 (s² predicts 4x)."""
    exact = howell_parallel(1, 1, 1)
    assert exact == pytest.approx(0.19982, abs=1e-5)  # the catalogue's value
    coarse = squares_form_factor(0.25) / exact - 1
    fine = squares_form_factor(0.125) / exact - 1
    assert abs(fine) < 5e-3
    assert abs(fine) < abs(coarse) / 3


# -- energy ---------------------------------------------------------------------------------------
def test_energy_closed_box():
    """What the emitter gives equals what the surfaces absorb, π·Σ A (1 − ρ) H = π·Σ A E, once
    the light has bounced out (200 bounces of ρ ≤ 0.6: 1e-44 left). The form factors are exact
    from each receiver's centre, so reciprocity (A_i F_ij = A_j F_ji) and with it the balance hold
    to the midpoint rule's error on neighbouring patches: measured 1.3e-4 at s = 0.5 and 1.2e-4
    at 0.25; held to 1e-3."""
    d = doc(box(top="e"), {"w": {"color": [0.6, 0.5, 0.4], "kd": 1.0},
                           "e": {"color": [0.3] * 3, "kd": 1, "emission": [1, 2, 3]}},
            {"patch_size": 0.5, "bounces": 200})  # fmt: skip
    world = World(load_scene(d))
    sol = world.radiosity
    inner = (np.einsum("nc,nc->n", sol.centre, sol.normal) > 0).astype(int)  # faces' inner side
    h = sol.irradiance[np.arange(len(sol)), inner]
    top = sol.centre[:, 1] > 0.99
    rho = np.where(top[:, None], 0.3, [0.6, 0.5, 0.4])
    emitted = (sol.area[:, None] * np.where(top[:, None], [1.0, 2.0, 3.0], 0.0)).sum(axis=0)
    absorbed = (sol.area[:, None] * (1 - rho) * h).sum(axis=0)
    assert world.scale == 1.0  # normalised areas are the document's: the top face is 4
    np.testing.assert_allclose(emitted, [4.0, 8.0, 12.0])
    np.testing.assert_allclose(absorbed, emitted, rtol=1e-3)
    assert np.abs(sol.unshot).max() < 1e-30


# -- emission ------------------------------------------------------------------------------------
def test_emission_seen_directly_in_a_mirror_and_through_glass():
    """No radiosity: an emitter adds E to the local term of every ray that hits it, lights
    nothing else; seen in a mirror of kr = 0.5 it is 0.5·E, through two glass faces of kt = 0.5
    0.25·E. Exact (products by powers of 2, sums with zeros)."""
    lamp = {"type": "polygon", "vertices": [[-1, -1, -2], [1, -1, -2], [1, 1, -2], [-1, 1, -2]],
            "material": "lamp"}  # fmt: skip
    mirror = {"type": "polygon", "vertices": [[-1, -1, 2], [-1, 1, 2], [1, 1, 2], [1, -1, 2]],
              "material": "mirror"}  # fmt: skip
    wall = {"type": "polygon", "vertices": [[-3, -1, -1], [-3, -1, 1], [-3, 1, 1], [-3, 1, -1]],
            "material": "white"}  # fmt: skip
    mats = {"lamp": {"ka": 0, "kd": 0, "emission": [0.25, 0.5, 2.0]},
            "mirror": {"ka": 0, "kd": 0, "kr": 0.5}, "white": {"ka": 0.0, "kd": 0.9}}  # fmt: skip
    e = np.array([0.25, 0.5, 2.0], np.float32)
    direct = doc([lamp, wall], mats, eye=(0, 0, 0), look=(0, 0, -1), fov=20, size=9)
    img = render_image(World(load_scene(direct)), 4)
    np.testing.assert_array_equal(img, np.broadcast_to(e, img.shape))
    mirrored = doc([lamp, mirror, wall], mats, eye=(0, 0, 0), look=(0, 0, 1), fov=20, size=9,
                   max_depth=1)  # fmt: skip
    img = render_image(World(load_scene(mirrored)), 4)
    np.testing.assert_array_equal(img, np.broadcast_to(np.float32(0.5) * e, img.shape))
    glass = [{"type": "polygon", "vertices": [[-1, -1, z], [1, -1, z], [1, 1, z], [-1, 1, z]],
              "material": "glass"} for z in (-0.5, -0.6)]  # fmt: skip
    mats["glass"] = {"ka": 0, "kd": 0, "kt": 0.5, "ior": 1.0}  # a slab that does not bend
    through = doc([lamp, *glass], mats, eye=(0, 0, 0), look=(0, 0, -1), fov=20, size=9,
                  max_depth=2)  # fmt: skip
    img = render_image(World(load_scene(through)), 4)  # two faces of kt = 0.5: 0.25·E
    np.testing.assert_array_equal(img, np.broadcast_to(np.float32(0.25) * e, img.shape))
    side = doc([lamp, wall], mats, eye=(0, 0, 0), look=(-3, 0, 0), fov=20, size=9)
    assert not render_image(World(load_scene(side)), 4).any()  # the wall stays black


# -- the scene model, and scenes without the extensions ------------------------------------------
def test_defaults_leave_the_canonical_form_alone():
    plain = doc(box(), {"w": {"kd": 0.5}})
    explicit = doc(box(), {"w": {"kd": 0.5, "emission": [0, 0, 0]}})
    assert canonical_json(load_scene(explicit)) == canonical_json(load_scene(plain))
    assert b"emission" not in canonical_json(load_scene(plain))
    assert b"radiosity" not in canonical_json(load_scene(plain))
    world = World(load_scene(plain))
    assert not world.extended and world.radiosity is None
    with_r = canonical_json(load_scene(doc(box(), {"w": {}}, {})))
    assert b'"radiosity":{"bounces":8}' in with_r


@pytest.mark.parametrize("bad,loc", [
    ({"radiosity": {"bounces": -1}}, "radiosity.bounces"),
    ({"radiosity": {"patch_size": 0}}, "radiosity.patch_size"),
    ({"radiosity": {"patches": 3}}, "radiosity.patches"),
])  # fmt: skip
def test_radiosity_block_is_checked(bad, loc):
    with pytest.raises(SceneError) as err:
        load_scene({**doc(box(), {"w": {}}), **bad})
    assert loc in str(err.value)


def test_negative_emission_refused():
    with pytest.raises(SceneError) as err:
        load_scene(doc(box(), {"w": {"emission": [1, -1, 0]}}))
    assert "materials.w.emission" in str(err.value)


# -- every surface type, tiling, shipping ---------------------------------------------------------
def mixed(seed=0):
    """Every surface type under one point light and an emitter, radiosity on."""
    objects = [
        {"type": "plane", "point": [0, -1, 0], "normal": [0, 1, 0], "material": "floor"},
        {"type": "sphere", "center": [-0.8, -0.4, 0], "radius": 0.6, "material": "red"},
        {"type": "cone", "base": [0.9, -1, -0.3], "base_radius": 0.4, "apex": [0.9, 0.2, -0.3],
         "apex_radius": 0.1, "material": "white"},
        {"type": "polygon", "vertices": [[-2, -1, -2], [2, -1, -2], [2, 2, -2], [0, 1, -2],
                                         [-2, 2, -2]], "material": "white"},
        {"type": "triangles", "vertices": [[0, -1, 0.8], [0.8, -1, 0.8], [0.4, 0, 0.5]],
         "faces": [[0, 1, 2]], "material": "red"},
        {"type": "polygon", "vertices": [[-0.5, 1.9, -0.5], [0.5, 1.9, -0.5], [0.5, 1.9, 0.5],
                                         [-0.5, 1.9, 0.5]], "material": "lamp"},
    ]  # fmt: skip
    mats = {"floor": {"color": [0.8, 0.8, 0.8], "kd": 0.8, "checker": {"color": [0.3, 0.3, 0.3],
                                                                      "size": 0.5}},
            "red": {"color": [0.9, 0.2, 0.2], "kd": 0.7, "ks": 0.3, "kr": 0.2},
            "white": {"color": [0.9, 0.9, 0.9], "kd": 0.8},
            "lamp": {"color": [1, 1, 1], "kd": 0.5, "emission": [3, 3, 3]}}  # fmt: skip
    return doc(objects, mats, {"patch_size": 0.4, "bounces": 3},
               lights=[{"type": "point", "position": [2, 1.5, 2], "color": [0.7, 0.7, 0.7]}],
               eye=(0, 0.5, 4), look=(0, 0, 0), fov=50, size=40, max_depth=2,
               seed=seed)  # fmt: skip


@pytest.fixture(scope="module")
def mixed_world():
    return World(load_scene(mixed()))


def test_whatever_the_tiling(mixed_world):
    img = render_image(mixed_world, 7)
    assert np.isfinite(img).all() and img.max() > 0
    np.testing.assert_array_equal(img, render_image(mixed_world, 64))
    par, _ = render_parallel(load_scene(mixed()), tile_size=16, workers=2)
    np.testing.assert_array_equal(img, par)


def test_solution_is_plain_data_and_deterministic(mixed_world):
    sol = mixed_world.radiosity
    assert mixed_world.radiosity_counters["embree_rays"] > 0  # the solve's rays, kept apart
    back = RadiositySolution.from_bytes(sol.to_bytes())
    for name, arr in sol.as_dict().items():
        np.testing.assert_array_equal(getattr(back, name), arr)
    again = solve(World(load_scene(mixed()), radiosity=back))
    np.testing.assert_array_equal(again.irradiance, sol.irradiance)
    shipped = World(load_scene(mixed()), radiosity=back)
    np.testing.assert_array_equal(render_image(shipped, 16), render_image(mixed_world, 16))
    other = World(load_scene(mixed(seed=1))).radiosity  # visibility rays drawn from image.seed
    assert not np.array_equal(other.irradiance, sol.irradiance)


def test_every_surface_type_gets_patches(mixed_world):
    sol = mixed_world.radiosity
    prims = mixed_world.prims
    owners = set(sol.owner.tolist())
    assert -1 in owners  # the plane
    assert 0 in owners  # the sphere
    assert prims.n_spheres in owners  # the cone
    assert prims.n_spheres + prims.n_cones in owners  # the non-convex polygon
    assert any(o >= prims.n_analytic for o in owners)  # triangles (and the convex lamp's fan)
    assert (sol.irradiance.max(axis=(1, 2)) > 0).mean() > 0.5


def test_too_fine_a_patch_size_is_coarsened(monkeypatch):
    from tracer import radiosity

    monkeypatch.setattr(radiosity, "MAX_PAIRS", 2e4)
    d = doc(box(), {"w": {"color": [0.5] * 3, "kd": 1.0, "emission": [0.5] * 3}},
            {"patch_size": 0.1, "bounces": 2})  # fmt: skip
    world = World(load_scene(d))
    sol = world.radiosity
    assert len(sol) ** 2 <= 2e4 and float(sol.patch_size) > 0.1
    img = render_image(world, 16)  # still the furnace's exact series
    np.testing.assert_allclose(img, truncated(0.5, 0.5, 2), rtol=FURNACE_RTOL, atol=0)


def test_meshes_too_fine_to_coarsen_are_an_error(monkeypatch):
    from tracer import radiosity

    monkeypatch.setattr(radiosity, "MAX_PAIRS", 1e3)
    k = np.arange(60)
    verts = np.stack([k * 0.01, np.zeros(60), np.zeros(60)], 1).tolist()
    verts += (np.array(verts) + [0.0, 0.01, 0.0]).tolist()
    faces = [[i, i + 1, 60 + i] for i in range(59)]
    d = doc([{"type": "triangles", "vertices": verts, "faces": faces, "material": "w"}],
            {"w": {}}, {})  # fmt: skip
    with pytest.raises(ValueError, match="cannot take part in radiosity"):
        World(load_scene(d))
