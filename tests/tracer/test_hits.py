"""The hits stage (tracer/native: kernel.c on Embree 4) against a brute-force oracle.

tests/hits_oracle.py tests every ray against every primitive with the float64 reference formulas
of tracer/geometry/*.py. The kernel computes each test by the same operations (compiled with
-ffp-contract=off), refines triangle hits on their plane the same way and breaks exact ties the
same way (the lower kind, then index), so t, kind and index must be equal bit for bit; triangle
barycentrics are Embree's float32 ones, compared within their float32 rounding.
"""

from __future__ import annotations

import math
from pathlib import Path

import hits_oracle
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from scenes import one_scene
from tracer import shading
from tracer.geometry import sphere as sphere_geo
from tracer.hits import MISS, POLYGON, TRIANGLE
from tracer.loading import load_scene
from tracer.spawn import spawn
from tracer.surfaces import surfaces
from tracer.world import World

SPD = Path(__file__).resolve().parents[1] / "data" / "spd"


def star(rng, centre, points: int = 5) -> list:
    """A non-convex star polygon in a random plane through centre."""
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    a = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(n, a)
    r = rng.uniform(0.3, 0.9)
    out = []
    for k in range(2 * points):
        ang = math.pi * k / points
        rr = r if k % 2 == 0 else 0.4 * r
        out.append((centre + rr * (math.cos(ang) * a + math.sin(ang) * b)).tolist())
    return out


def random_doc(seed: int = 7) -> dict:
    """Overlapping and nested spheres, cones (cylinders, pointed, truncated), non-convex stars,
    a triangle soup and a plane, all in one 4-unit box."""
    rng = np.random.default_rng(seed)
    objs: list[dict] = [{"type": "plane", "point": [0, -2.5, 0], "normal": [0.1, 1, 0],
                         "material": "m"}]  # fmt: skip
    for _ in range(30):
        objs.append({"type": "sphere", "center": rng.uniform(-2, 2, 3).tolist(),
                     "radius": float(rng.uniform(0.1, 0.8)), "material": "m"})  # fmt: skip
    objs.append({"type": "sphere", "center": [0.3, 0.3, 0.3], "radius": 0.2, "material": "m"})
    objs.append({"type": "sphere", "center": [0.3, 0.3, 0.3], "radius": 0.5, "material": "m"})
    for k in range(20):
        base = rng.uniform(-2, 2, 3)
        apex = base + rng.normal(size=3) * 0.8
        r0 = float(rng.uniform(0.05, 0.4))
        r1 = r0 if k % 3 == 0 else (0.0 if k % 3 == 1 else float(rng.uniform(0.05, 0.4)))
        objs.append({"type": "cone", "base": base.tolist(), "apex": apex.tolist(),
                     "base_radius": r0, "apex_radius": r1, "material": "m"})  # fmt: skip
    for _ in range(10):
        objs.append({"type": "polygon", "vertices": star(rng, rng.uniform(-2, 2, 3)),
                     "material": "m"})  # fmt: skip
    v = rng.uniform(-2, 2, (60, 3))
    objs.append({"type": "triangles", "vertices": v.tolist(),
                 "faces": np.arange(60).reshape(20, 3).tolist(), "material": "m"})  # fmt: skip
    return one_scene(objs, {"m": {"color": [0.5, 0.5, 0.5]}})


def uv_bound(prims, f, o, d) -> np.ndarray:
    """The float32 error bound of Embree's barycentrics for rays (o, d) on triangles f.

    Embree computes (u, v) by the watertight test in float32, from float32 corners and ray:
    - rounding them (2^-24 of M, the largest coordinate) moves the hit point by that much, so
      (u, v) by up to that over the triangle's height 2A/L (A its area, L its longest edge);
    - each edge function is a difference of products of coordinates of size R (the corners
      seen from the ray origin), and u one of three such over their sum, 2A·|cos θ| (θ the angle
      to the normal): 2^-24 · R² over 2A·|cos θ| a rounding.
    Eight of each bound it (measured on these scenes: at most 1.4 of one)."""
    c = prims.tri_corners[f]
    reach = np.abs(c - o[:, None, :]).max(axis=(1, 2))
    area2 = np.linalg.norm(np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]), axis=1)
    cos = np.abs((d * prims.tri_ng[f]).sum(axis=1))
    size = np.maximum(np.abs(c).max(axis=(1, 2)), np.abs(o).max(axis=1))
    edge = np.linalg.norm(c - np.roll(c, 1, axis=1), axis=2).max(axis=1)
    return 8 * 2.0**-24 * (size * edge + reach * reach / cos) / area2


def same_hits(kern, want, prims, o, d) -> None:
    """t and kind bit for bit; the index too, except for a ray through the edge two triangles
    share (at the same t), within Embree's float32 error of it: there either answer is right;
    triangle barycentrics within their float32 error bound (uv_bound)."""
    for field in ("t", "kind"):
        np.testing.assert_array_equal(getattr(kern, field), getattr(want, field), err_msg=field)
    tri = want.kind == TRIANGLE
    edge = np.flatnonzero(tri & (kern.idx != want.idx))
    for h in (kern, want):
        u, v = h.u[edge], h.v[edge]
        gap = np.minimum(np.minimum(u, v), 1.0 - u - v)
        assert (gap <= uv_bound(prims, h.idx[edge], o[edge], d[edge])).all(), (edge, gap)
    np.testing.assert_array_equal(kern.idx[~tri], want.idx[~tri], err_msg="idx")
    same = np.flatnonzero(tri & (kern.idx == want.idx))
    bound = uv_bound(prims, want.idx[same], o[same], d[same])
    for field in ("u", "v"):
        err = np.abs(getattr(kern, field)[same] - getattr(want, field)[same])
        assert (err <= bound).all(), (field, err.max(), bound[err.argmax()])
    # edges are rare, not a loophole: measured 1.4 % at most (rings_s2's floor quad, whose
    # diagonal the symmetric view puts 10 of 736 pixel centres on)
    assert edge.size <= 0.02 * max(1, tri.sum())


def random_rays(world: World, rng, n: int):
    o = world.to_local(rng.uniform(-3, 3, (n, 3)))
    d = rng.normal(size=(n, 3))
    return o, d / np.linalg.norm(d, axis=1)[:, None]


def test_every_hit_and_shadow_is_the_brute_force_answer():
    """20,000 rays from all over the box (inside solids too), then rays spawned from their hits
    as the tracer spawns them (origin primitive, outward side; half of them into the solid they
    leave): t, kind and index of every hit, and every shadow answer, are the oracle's."""
    world = World(load_scene(random_doc()))
    prims, stage = world.prims, world.hits
    rng = np.random.default_rng(3)
    o, d = random_rays(world, rng, 20_000)
    n = len(o)
    none = np.full(n, -1)
    want = hits_oracle.closest(prims, o, d, none)
    same_hits(stage.closest(o, d, none), want, prims, o, d)
    assert (want.kind != MISS).mean() > 0.5  # most rays hit something: the test has teeth
    assert (want.kind == TRIANGLE).sum() > 1000  # and many hit triangles
    assert {1, 2, 3, 4, 5} <= set(want.kind.tolist())  # every kind is hit
    dist = rng.uniform(0.0, 3.0, n)
    np.testing.assert_array_equal(stage.occluded(o, d, dist, none),
                                  hits_oracle.occluded(prims, o, d, dist, none))  # fmt: skip
    # secondary rays: from each hit point, in a random direction, offset as the tracer does
    rows = np.flatnonzero(want.kind != MISS)
    s = surfaces(prims, want, rows, o[rows], d[rows])
    nd = rng.normal(size=(rows.size, 3))
    nd /= np.linalg.norm(nd, axis=1)[:, None]
    so, outward = spawn(s.p, s.ng, nd, s.off)
    assert 0.3 < outward.mean() < 0.7
    same_hits(stage.closest(so, nd, s.prim, outward),
              hits_oracle.closest(prims, so, nd, s.prim, outward), prims, so, nd)  # fmt: skip
    dist = rng.uniform(0.0, 3.0, rows.size)
    np.testing.assert_array_equal(
        stage.occluded(so, nd, dist, s.prim, outward),
        hits_oracle.occluded(prims, so, nd, dist, s.prim, outward),
    )


@pytest.mark.parametrize("name", sorted(p.stem for p in SPD.glob("*.nff")))
def test_spd_eye_rays_and_their_reflections_are_the_brute_force_answer(name):
    """The ten SPD scenes of tests/data (spheres, cylinders, cones, concave polygons, triangle
    meshes) at 32x32: the eye rays and the reflected rays from their hits, against the oracle.
    gears stacks its gears face on face, so rays meet two coincident faces at the same t, which
    both give to the lower index."""
    scene = load_scene(SPD / f"{name}.nff").with_image(width=32, height=32, spp=1)
    world = World(scene)
    r, c = np.divmod(np.arange(32 * 32), 32)
    d = world.camera.directions(r, c, np.full(r.size, 0.5), np.full(r.size, 0.5))
    o = np.broadcast_to(world.camera.eye, d.shape).copy()
    none = np.full(len(o), -1)
    want = hits_oracle.closest(world.prims, o, d, none)
    same_hits(world.hits.closest(o, d, none), want, world.prims, o, d)
    rows = np.flatnonzero(want.kind != MISS)
    assert rows.size > 50
    s = surfaces(world.prims, want, rows, o[rows], d[rows])
    nf = s.ns * np.where((s.ns * d[rows]).sum(axis=1) > 0.0, -1.0, 1.0)[:, None]
    rd = shading.reflect(d[rows], nf)
    so, outward = spawn(s.p, s.ng, rd, s.off)
    want = hits_oracle.closest(world.prims, so, rd, s.prim, outward)
    same_hits(world.hits.closest(so, rd, s.prim, outward), want, world.prims, so, rd)


def test_a_tie_between_coincident_polygons_goes_to_the_first_listed():
    """Two identical non-convex polygons at the same place: every ray meets both at the same t.
    The kernel gives such a tie to the lower index, whatever order Embree visits them in, so
    the polygon listed first is seen, in either listing order."""
    notch = [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [0, 0, 0], [-1, 1, 0]]
    mats = {"red": {"color": [1, 0, 0]}, "blue": {"color": [0, 0, 1]}}
    red = {"type": "polygon", "material": "red", "vertices": notch}
    blue = {"type": "polygon", "material": "blue", "vertices": notch}
    for first, second in ((red, blue), (blue, red)):
        world = World(load_scene(one_scene([first, second], mats)))
        r, c = np.divmod(np.arange(41 * 31), 41)
        d = world.camera.directions(r, c, np.full(r.size, 0.5), np.full(r.size, 0.5))
        o = np.broadcast_to(world.camera.eye, d.shape).copy()
        h = world.hits.closest(o, d, np.full(len(o), -1))
        hit = h.kind == POLYGON
        assert hit.sum() > 100 and (h.idx[hit] == 0).all()
        rows = np.flatnonzero(hit)
        mat = surfaces(world.prims, h, rows, o[rows], d[rows]).mat
        assert set(world.materials.names[m] for m in mat) == {first["material"]}


def test_the_fused_shading_is_the_numpy_shading():
    """NativeHits.shade (shading.local in C, shadow rays cast from C) against
    shading.local_arrays on every first hit of 20,000 rays, three lights and materials with and
    without diffuse and specular terms: the same shadow-ray count and the same radiance, to the
    last bit except where pow differs (numpy's `**` is AVX-512 SVML on this CPU, libm's pow in C:
    each within an ulp of the exact power, so two ulps (4.4e-16) apart at most, which the sums
    after it cannot grow relative to the result: 1e-15; measured 4.4e-16)."""
    doc = random_doc()
    doc["lights"] = [{"type": "point", "position": [3, 4, 5], "color": [0.8, 0.7, 0.6]},
                     {"type": "point", "position": [-4, 1, -2], "color": [0.3, 0.3, 0.4]},
                     {"type": "point", "position": [0.3, 0.3, 0.3]}]  # fmt: skip
    doc["materials"] = {
        "m": {"color": [0.6, 0.5, 0.4], "ka": 0.1, "kd": 0.7, "ks": 0.3, "shininess": 40},
        "shiny": {"color": [0.2, 0.2, 0.2], "kd": 0.1, "ks": 0.9, "shininess": 213.5},
        "dark": {"color": [0.5, 0.5, 0.5], "ka": 0.3, "kd": 0.0, "ks": 0.0},
    }
    for i, obj in enumerate(doc["objects"]):
        obj["material"] = ("m", "shiny", "dark")[i % 3]
    world = World(load_scene(doc))
    rng = np.random.default_rng(5)
    o, d = random_rays(world, rng, 20_000)
    h = world.hits.closest(o, d, np.full(len(o), -1))
    rows = np.flatnonzero(h.kind != 0)
    s = surfaces(world.prims, h, rows, o[rows], d[rows])
    dh = d[rows]
    nf = s.ns * np.where((s.ns * dh).sum(axis=1) > 0.0, -1.0, 1.0)[:, None]
    color = shading.surface_color(world, s.mat, s.p)
    fused_stats, array_stats = {"shadow": 0}, {"shadow": 0}
    calls = []
    kernel_shade = world.hits.shade
    world.hits.shade = lambda *args: calls.append(len(args[1].p)) or kernel_shade(*args)
    fused = shading.local(world, s, nf, dh, color, fused_stats)  # the kernel's fused path
    assert calls == [len(rows)]
    arrays = shading.local_arrays(world, s, nf, dh, color, array_stats)
    assert fused_stats == array_stats and array_stats["shadow"] > 20_000
    np.testing.assert_allclose(fused, arrays, rtol=1e-15, atol=0)
    assert (fused == arrays).all(axis=1).mean() > 0.99  # measured: 99.9 %
    world.hits.record = []  # while rays are recorded the arrays path runs (its rays are kept)
    np.testing.assert_array_equal(shading.local(world, s, nf, dh, color, {"shadow": 0}), arrays)
    assert calls == [len(rows)]
    assert any(kind == "occluded" for kind, *_ in world.hits.record)


@pytest.mark.parametrize("distance", [3e3, 3e6, 1e8])
def test_a_far_camera_sees_exactly_what_the_float64_test_sees(distance):
    """A telephoto view of a sphere from `distance` scene half-sizes along a diagonal: the eye
    ray of every pixel hits the sphere exactly where the float64 test says it does. Embree sees
    the float32 ray, whose direction's rounding moves it sideways by ~3e-8 of the distance (0.1 of
    the sphere's radius at 3e6); the padded boxes and Embree's robust traversal still send every
    grazing ray to the float64 test."""
    eye = [distance / math.sqrt(3.0)] * 3
    fov = 2.0 * math.degrees(math.atan(1.05 / distance))
    camera = {"eye": eye, "look_at": [0, 0, 0], "up": [0, 1, 0], "fov_y_deg": fov}
    doc = one_scene([{"type": "sphere", "center": [0, 0, 0], "radius": 1, "material": "m"}],
                    {"m": {"color": [1, 1, 1]}}, camera=camera, width=400, height=400)  # fmt: skip
    world = World(load_scene(doc))
    r, c = np.divmod(np.arange(400 * 400), 400)
    d = world.camera.directions(r, c, np.full(r.size, 0.5), np.full(r.size, 0.5))
    o = np.broadcast_to(world.camera.eye, d.shape).copy()
    h = world.hits.closest(o, d, np.full(len(o), -1))
    p = world.prims
    t = sphere_geo.intersect(np.repeat(p.sph_center, len(o), 0), np.repeat(p.sph_radius, len(o)),
                             o, d)  # fmt: skip
    assert np.isfinite(t).sum() > 100_000
    np.testing.assert_array_equal(h.t, t)


# -- a property: a ray spawned from any hit on any primitive never meets that surface again -----
# each shape with a point inside it (a solid's interior, or a flat shape's own surface) and, for
# flat shapes, their normal: a ray through that point must meet the shape
SHAPES = {
    "sphere": ({"type": "sphere", "center": [0.1, -0.2, 0.3], "radius": 1.0},
               (0.1, -0.2, 0.3), None),
    "cone": ({"type": "cone", "base": [0, -1, 0.2], "base_radius": 0.9, "apex": [0.3, 1, 0],
              "apex_radius": 0.3}, (0.15, 0.0, 0.1), None),
    "cylinder": ({"type": "cone", "base": [0, -1, 0], "base_radius": 0.6, "apex": [0, 1, 0],
                  "apex_radius": 0.6}, (0.0, 0.0, 0.0), None),
    "polygon": ({"type": "polygon",
                 "vertices": [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [0, 0, 0], [-1, 1, 0]]},
                (0.3, 0.2, 0.0), (0.0, 0.0, 1.0)),  # (0.3, 0.2): below the notch's V
    "triangles": ({"type": "triangles", "vertices": [[-1, -1, 0], [1, -1, 0], [0, 1, 0.2]],
                   "faces": [[0, 1, 2]]}, (0.0, -1 / 3, 0.2 / 3), (0.0, -0.1, 1.0)),  # centroid
}  # fmt: skip
unit3 = st.tuples(*[st.floats(-1, 1, allow_nan=False)] * 3).filter(
    lambda v: 0.05 < math.sqrt(sum(x * x for x in v))
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(shape=st.sampled_from(sorted(SHAPES)), log_scale=st.integers(-4, 6),
       shift=st.sampled_from([0.0, 1e5]), aim=unit3, out=unit3)  # fmt: skip
def test_a_ray_spawned_from_a_hit_never_meets_its_own_surface_again(shape, log_scale, shift, aim,
                                                                    out):  # fmt: skip
    """For each primitive kind alone in a scene, scaled by 10^-4 .. 10^6 and moved 1e5 away: a
    ray from outside through a point inside the primitive (so it must hit it), and from that
    hit a ray spawned as the tracer does in direction `out`. Leaving by the outer side it meets
    nothing (every primitive is convex seen from outside, or flat); leaving into a solid at
    least 0.01 off the tangent plane, it meets the far side past a chord of at least 0.02 of
    the size (a sphere's is 2r·cos), so never at its own starting point: t > 1e-4 (an open cone
    may also let it out by an end: a miss)."""
    from scenes import transformed

    scale = 10.0**log_scale
    obj, inside, flat = SHAPES[shape]
    a = np.array(aim) / np.linalg.norm(aim)
    if flat is not None:  # not along the plane: a grazing ray need not meet a flat shape
        assume(abs(a @ flat) > 0.1 * np.linalg.norm(flat))
    doc = transformed(one_scene([{**obj, "material": "m"}], {"m": {}}), scale, (shift,) * 3)
    world = World(load_scene(doc))
    target = world.to_local(np.asarray(inside)[None, :] * scale + shift)
    o = target - 4.0 * a  # normalised space: the scene is about 2 across, so o is outside
    d = a[None, :]
    h = world.hits.closest(o, d, np.array([-1]))
    open_ends = obj["type"] == "cone"  # a ray through an open cone may leave by its ends
    if open_ends:
        assume(h.kind[0] != MISS)
    assert h.kind[0] != MISS  # the ray passes through the primitive
    s = surfaces(world.prims, h, np.array([0]), o, d)
    w = np.array(out, float)[None, :] / np.linalg.norm(out)
    so, outward = spawn(s.p, s.ng, w, s.off)
    h2 = world.hits.closest(so, w, s.prim, outward)
    if outward[0] or flat is not None:
        assert h2.kind[0] == MISS, (h2.kind, h2.t)
    else:
        assume(float(-(s.ng @ w[0])[0]) > 0.01)
        assert (h2.kind[0] != MISS or open_ends) and h2.t[0] > 1e-4, (h2.kind, h2.t)
