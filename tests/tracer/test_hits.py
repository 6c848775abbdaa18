"""The native hits stage (tracer/native: kernel.c on Embree's C API) against the numpy hull walk.

The two must give the same hits bit for bit: kernel.c computes every float64 test by the same
operations as tracer/geometry/*.py and refines triangle hits the same way, so the only answers
allowed to differ are exact ties between coincident surfaces (which the numpy walk breaks by
traversal order and the kernel by the lower index).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from scenes import one_scene
from tracer import native, shading
from tracer.geometry import sphere as sphere_geo
from tracer.intersect import POLYGON, TRIANGLE, Geometry
from tracer.render import render_image
from tracer.scene import load_scene
from tracer.world import SPAWN_EPS, World

SPD = Path(__file__).resolve().parents[3] / "shared" / "scenes" / "spd" / "nff"

needs_native = pytest.mark.skipif(
    native.mode() == "numpy" or native.load() is None,
    reason=f"native kernel unavailable: {native.unavailable_reason()}",
)


def build(doc_or_scene, kernel: str, monkeypatch) -> World:
    scene = load_scene(doc_or_scene) if isinstance(doc_or_scene, dict) else doc_or_scene
    with monkeypatch.context() as mp:
        mp.setenv("RAYFARM_KERNEL", kernel)
        return World(scene)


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


def same_hits(walk, kern) -> None:
    """The numpy walk's hits and the kernel's: see the test below."""
    for field in ("t", "kind", "idx"):
        np.testing.assert_array_equal(getattr(kern, field), getattr(walk, field), err_msg=field)
    for field in ("u", "v"):
        w, k = getattr(walk, field), getattr(kern, field)
        np.testing.assert_allclose(k, w, rtol=0, atol=4e-6, err_msg=field)
    assert (walk.kind == TRIANGLE).sum() > 1000  # enough triangle hits to compare


@needs_native
def test_every_hit_and_shadow_agrees_bit_for_bit_with_the_numpy_walk(monkeypatch):
    """40,000 rays from all over the box, then rays spawned from their hits as the tracer spawns
    them (origin primitive, outward side; half of them into the solid they leave): t, kind,
    index of every hit and every shadow answer are identical. Triangle barycentrics are
    Embree's float32 ones: identical where the walk found the triangle from the ray's own
    origin, within 4e-6 where it had restarted past a hull face. Embree then saw the float32
    point o + t·d as the origin: rounding it (|coordinates| < 2 normalised, so <= 1.2e-7 each,
    2e-7 in all) moves a barycentric by up to that over the triangle's height, whose smallest in
    this scene is 0.072 normalised: 2.9e-6, plus Embree's own float32 arithmetic (measured:
    1.6e-6 at most).

    The first rays start outside every hull: the walk tests the hulls holding a ray's origin
    only for the surface the ray leaves and for the eye (the tracer's two kinds of origin), so an
    undeclared origin inside a hull is outside its contract (the kernel has no such limit)."""
    doc = random_doc()
    walk, kern = (build(doc, k, monkeypatch).geometry for k in ("numpy", "native"))
    assert type(walk) is Geometry and type(kern).__name__ == "NativeGeometry"
    rng = np.random.default_rng(3)
    world = build(doc, "native", monkeypatch)
    o = world.to_local(rng.uniform(-3, 3, (60_000, 3)))
    gap = np.linalg.norm(o[:, None, :] - walk.ball_c[None], axis=2) - walk.ball_r[None]
    o = o[(gap > 0.0).all(axis=1)][:40_000]
    n = len(o)
    assert n == 40_000
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    none = np.full(n, -1)
    a, b = walk.closest(o, d, none), kern.closest(o, d, none)
    same_hits(a, b)
    assert (a.kind != 0).mean() > 0.5  # most rays hit something: the comparison has teeth
    assert {2, 3, 4, 5} <= set(a.kind.tolist())  # triangles, spheres, cones, polygons
    dist = rng.uniform(0.0, 3.0, n)
    np.testing.assert_array_equal(kern.occluded(o, d, dist, none), walk.occluded(o, d, dist, none))
    # secondary rays: from each hit point, in a random direction, as shading.spawn offsets them
    rows = np.flatnonzero(a.kind != 0)
    s = world.surface(a, rows, o[rows], d[rows])
    nd = rng.normal(size=(rows.size, 3))
    nd /= np.linalg.norm(nd, axis=1)[:, None]
    so, outward = shading.spawn(s.p, s.ng, nd, SPAWN_EPS)
    same_hits(walk.closest(so, nd, s.prim, outward), kern.closest(so, nd, s.prim, outward))
    dist = rng.uniform(0.0, 3.0, rows.size)
    np.testing.assert_array_equal(kern.occluded(so, nd, dist, s.prim, outward),
                                  walk.occluded(so, nd, dist, s.prim, outward))  # fmt: skip


@needs_native
@pytest.mark.skipif(not SPD.is_dir(), reason=f"no SPD scenes at {SPD}")
@pytest.mark.parametrize("name", ["balls_s4", "mount_s6", "rings_s7", "teapot_s12", "tetra_s6",
                                  "tree_s11"])  # fmt: skip
def test_spd_images_are_bit_identical_under_both_hits_stages(name, monkeypatch):
    """Six SPD scenes at 64x64, depth 5: the same bits. (gears_s4 is left out: its gears are
    stacked face on face, and 2 of 65,536 pixels at 256x256 hit one of two coincident faces at
    exactly the same t, where the two stages' tie rules differ.)"""
    scene = load_scene(SPD / f"{name}.nff").with_image(width=64, height=64, spp=1, max_depth=5)
    walk, kern = (render_image(build(scene, k, monkeypatch), 32) for k in ("numpy", "native"))
    np.testing.assert_array_equal(kern, walk)


@needs_native
def test_a_tie_between_coincident_polygons_goes_to_the_first_listed(monkeypatch):
    """Two identical non-convex polygons at the same place: every ray meets both at the same t.
    The kernel gives such a tie to the lower index, whatever order Embree visits them in, so
    the polygon listed first is seen, in either listing order."""
    notch = [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [0, 0, 0], [-1, 1, 0]]
    mats = {"red": {"color": [1, 0, 0]}, "blue": {"color": [0, 0, 1]}}
    red = {"type": "polygon", "material": "red", "vertices": notch}
    blue = {"type": "polygon", "material": "blue", "vertices": notch}
    for first, second in ((red, blue), (blue, red)):
        world = build(one_scene([first, second], mats), "native", monkeypatch)
        r, c = np.divmod(np.arange(41 * 31), 41)
        d = world.camera.directions(r, c, np.full(r.size, 0.5), np.full(r.size, 0.5))
        o = np.broadcast_to(world.camera.eye, d.shape).copy()
        h = world.geometry.closest(o, d, np.full(len(o), -1))
        hit = h.kind == POLYGON
        assert hit.sum() > 100 and (h.idx[hit] == 0).all()
        rows = np.flatnonzero(hit)
        mat = world.surface(h, rows, o[rows], d[rows]).mat
        assert set(world.materials.names[m] for m in mat) == {first["material"]}


def test_the_kernel_is_chosen_by_rayfarm_kernel(monkeypatch):
    """numpy always gives the hull walk; a value that is not a mode is refused by name."""
    doc = one_scene([{"type": "sphere", "center": [0, 0, 0], "radius": 1, "material": "m"}],
                    {"m": {"color": [1, 1, 1]}})  # fmt: skip
    assert type(build(doc, "numpy", monkeypatch).geometry) is Geometry
    monkeypatch.setenv("RAYFARM_KERNEL", "fast")
    with pytest.raises(ValueError, match="RAYFARM_KERNEL must be auto, native or numpy"):
        World(load_scene(doc))


def test_without_a_compiler_auto_falls_back_and_native_says_why(monkeypatch, tmp_path):
    """A machine with no C compiler still renders (numpy walk) under auto, and says why the
    kernel is missing; RAYFARM_KERNEL=native there is an error naming the compiler."""
    monkeypatch.setenv("RAYFARM_NATIVE_CACHE", str(tmp_path))  # nothing cached
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    monkeypatch.setattr(native, "_tried", False)
    monkeypatch.setattr(native, "_lib", None)
    monkeypatch.setattr(native, "_reason", None)
    with pytest.raises(RuntimeError, match="no-such-cc' was not found"):
        native.build()
    monkeypatch.setenv("RAYFARM_KERNEL", "auto")
    doc = one_scene([{"type": "sphere", "center": [0, 0, 0], "radius": 1, "material": "m"}],
                    {"m": {"color": [1, 1, 1]}}, width=8, height=6)  # fmt: skip
    world = World(load_scene(doc))
    assert type(world.geometry) is Geometry
    assert "no-such-cc" in native.unavailable_reason()
    assert native.describe().startswith("numpy (native kernel unavailable: ")
    assert np.isfinite(render_image(world)).all()
    monkeypatch.setenv("RAYFARM_KERNEL", "native")
    with pytest.raises(RuntimeError, match="RAYFARM_KERNEL=native, but the native kernel"):
        World(load_scene(doc))


def test_a_compiler_error_is_reported_with_its_message(monkeypatch, tmp_path):
    """The compiler's own words reach the caller (here: a 'compiler' that rejects everything)."""
    cc = tmp_path / "cc"
    cc.write_text("#!/bin/sh\necho 'kernel.c:1: error: this compiler says no' >&2\nexit 1\n")
    cc.chmod(0o755)
    monkeypatch.setenv("RAYFARM_NATIVE_CACHE", str(tmp_path / "cache"))
    with pytest.raises(RuntimeError, match="this compiler says no"):
        native.build(compiler=str(cc))
    assert not list((tmp_path / "cache").glob("*.so"))  # nothing half-written is cached


@needs_native
def test_a_prebuilt_kernel_needs_no_compiler(monkeypatch, tmp_path):
    """The cache key is the source, the library and the flags, not the compiler: a cache built
    elsewhere (the container image's build stage) serves a machine that has no compiler."""
    monkeypatch.setenv("RAYFARM_NATIVE_CACHE", str(tmp_path))
    built = native.build()
    assert built.parent == tmp_path
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    monkeypatch.setenv("PATH", str(tmp_path))  # no cc, no gcc
    assert native.build() == built


@needs_native
def test_the_fused_shading_is_the_numpy_shading(monkeypatch):
    """NativeGeometry.shade (shading.local in C, shadow rays cast from C) against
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
    world = build(doc, "native", monkeypatch)
    geo = world.geometry
    rng = np.random.default_rng(5)
    o = world.to_local(rng.uniform(-3, 3, (20_000, 3)))
    d = rng.normal(size=(len(o), 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    h = geo.closest(o, d, np.full(len(o), -1))
    rows = np.flatnonzero(h.kind != 0)
    s = world.surface(h, rows, o[rows], d[rows])
    dh = d[rows]
    nf = s.ns * np.where((s.ns * dh).sum(axis=1) > 0.0, -1.0, 1.0)[:, None]
    color = shading.surface_color(world, s.mat, s.p)
    fused_stats, array_stats = {"shadow": 0}, {"shadow": 0}
    fused = geo.shade(world, s, nf, dh, color, fused_stats)
    arrays = shading.local_arrays(world, s, nf, dh, color, array_stats)
    assert fused_stats == array_stats and array_stats["shadow"] > 20_000
    np.testing.assert_allclose(fused, arrays, rtol=1e-15, atol=0)
    assert (fused == arrays).all(axis=1).mean() > 0.99  # measured: 99.9 %
    # shading.local takes the fused path, except while rays are recorded (the arrays path
    # exposes its shadow rays to the record)
    np.testing.assert_array_equal(shading.local(world, s, nf, dh, color, {"shadow": 0}), fused)
    geo.record = []  # while rays are recorded the arrays path runs (its rays are kept)
    np.testing.assert_array_equal(shading.local(world, s, nf, dh, color, {"shadow": 0}), arrays)
    assert any(kind == "occluded" for kind, *_ in geo.record)


@needs_native
@pytest.mark.parametrize("distance", [3e3, 3e6, 1e8])
def test_a_far_camera_sees_exactly_what_the_float64_test_sees(distance, monkeypatch):
    """A telephoto view of a sphere from `distance` scene half-sizes along a diagonal: the eye
    ray of every pixel hits the sphere exactly where the float64 test says it does. Embree sees
    the float32 ray, whose direction's rounding moves it sideways by ~3e-8 of the distance (0.1 of
    the sphere's radius at 3e6); the padded boxes and Embree's robust traversal still send every
    grazing ray to the float64 test. (The numpy walk, whose float32 hull faces decide, misses
    186 of 113,980 pixels at 3e6.)"""
    eye = [distance / math.sqrt(3.0)] * 3
    fov = 2.0 * math.degrees(math.atan(1.05 / distance))
    camera = {"eye": eye, "look_at": [0, 0, 0], "up": [0, 1, 0], "fov_y_deg": fov}
    doc = one_scene([{"type": "sphere", "center": [0, 0, 0], "radius": 1, "material": "m"}],
                    {"m": {"color": [1, 1, 1]}}, camera=camera, width=400, height=400)  # fmt: skip
    world = build(doc, "native", monkeypatch)
    r, c = np.divmod(np.arange(400 * 400), 400)
    d = world.camera.directions(r, c, np.full(r.size, 0.5), np.full(r.size, 0.5))
    o = np.broadcast_to(world.camera.eye, d.shape).copy()
    h = world.geometry.closest(o, d, np.full(len(o), -1))
    g = world.geometry
    t = sphere_geo.intersect(np.repeat(g.sph_center, len(o), 0), np.repeat(g.sph_radius, len(o)),
                             o, d)  # fmt: skip
    assert np.isfinite(t).sum() > 100_000
    np.testing.assert_array_equal(h.t, t)


@needs_native
def test_threads_loading_the_kernel_at_once_all_get_it(monkeypatch, tmp_path):
    """The API builds Worlds in its worker threads. With nothing cached, the first load compiles
    (about a second); every other thread asking meanwhile waits for it and gets the kernel,
    rather than seeing "tried, not loaded" (None, or an error under RAYFARM_KERNEL=native)."""
    import threading

    monkeypatch.setenv("RAYFARM_NATIVE_CACHE", str(tmp_path))  # nothing cached: a compile
    monkeypatch.setenv("RAYFARM_KERNEL", "native")
    monkeypatch.setattr(native, "_tried", False)
    monkeypatch.setattr(native, "_lib", None)
    monkeypatch.setattr(native, "_reason", None)
    got: list = []

    def ask() -> None:
        try:
            got.append(native.load() is not None)
        except RuntimeError as exc:
            got.append(exc)

    threads = [threading.Thread(target=ask) for _ in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert got == [True] * 6
