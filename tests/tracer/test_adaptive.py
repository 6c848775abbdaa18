"""Rendering only what the image needs: adaptive sampling, adaptive depth, and no ray a material
does not ask for (counted in render_tile's stats).

Ray-counting rule (tracer/whitted.py): every ray of a kt term counts as `refracted`, including the
ray that total internal reflection turns back (it follows the reflected direction but carries kt);
`reflected` counts the kr terms only. Counts are exact: each test derives them from the scene's
geometry in float64 and checks that no pixel ray is within 1e-6 of a decision (hit or miss, TIR or
not), so rounding cannot move a ray across.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from scenes import feature_scene, one_scene
from tracer.adaptive import neighbour_contrast, render_tile_adaptive, sample_sums, spread
from tracer.identity import canonical_json
from tracer.loading import load_scene
from tracer.parallel import render_parallel
from tracer.render import render_image, render_tile
from tracer.sampling import progressive_offsets
from tracer.scene import SceneError
from tracer.tiles import Rect
from tracer.whitted import new_stats
from tracer.world import World

BG = [0.05, 0.05, 0.1]


def adaptive_doc(width: int = 32, height: int = 24, **adaptive) -> dict:
    doc = feature_scene(width, height)
    doc["image"]["adaptive"] = {"min_spp": 4, "max_spp": 32, "threshold": 0.02, **adaptive}
    return doc


# -- the scene options ---------------------------------------------------------------------------
def test_v1_documents_dump_as_before():
    """Without the new fields the image dumps exactly the five scene-v1 keys: canonical_json and
    scene_hash of every existing document are unchanged."""
    image = load_scene(feature_scene()).image
    assert set(image.model_dump()) == {"width", "height", "spp", "max_depth", "seed"}
    assert b"adaptive" not in canonical_json(load_scene(feature_scene()))
    doc = feature_scene()
    doc["image"].update(adaptive=None, min_weight=0)
    assert canonical_json(load_scene(doc)) == canonical_json(load_scene(feature_scene()))


def test_adaptive_round_trips_and_defaults():
    doc = feature_scene()
    doc["image"]["adaptive"] = {}
    scene = load_scene(doc)
    assert scene.image.adaptive.model_dump() == {"min_spp": 4, "max_spp": 64, "threshold": 0.01}
    again = load_scene(canonical_json(scene))
    assert again.image == scene.image


@pytest.mark.parametrize(
    ("image", "where"),
    [
        ({"adaptive": {"min_spp": 1}}, "image.adaptive.min_spp"),
        ({"adaptive": {"min_spp": 8, "max_spp": 4}}, "image.adaptive.max_spp"),
        ({"adaptive": {"threshold": -0.1}}, "image.adaptive.threshold"),
        ({"adaptive": {"threshold": math.inf}}, "image.adaptive.threshold"),
        ({"adaptive": {"max": 8}}, "image.adaptive.max"),
        ({"adaptive": {}, "spp": 4}, "image.spp"),
        ({"min_weight": -1e-3}, "image.min_weight"),
        ({"min_weight": math.nan}, "image.min_weight"),
    ],
)
def test_bad_options_name_the_field(image, where):
    doc = feature_scene()
    doc["image"].update(image)
    with pytest.raises(SceneError) as err:
        load_scene(doc)
    assert where in [e["loc"] for e in err.value.errors], err.value.errors


# -- progressive sample positions ----------------------------------------------------------------
def test_every_power_of_two_prefix_is_stratified():
    """The first 2^k samples of a pixel put exactly one sample in each cell of every 2^a × 2^b
    grid with a + b = k (a (0, k, 2)-net), k = 1 ... 6, for several pixels and seeds."""
    for seed, (r, c) in [(0, (0, 0)), (0, (5, 17)), (7, (123, 4)), (2**31, (3, 3))]:
        sx, sy = progressive_offsets(seed, np.array([r]), np.array([c]), 0, 64)
        assert (sx >= 0).all() and (sx < 1).all() and (sy >= 0).all() and (sy < 1).all()
        for k in range(1, 7):
            n = 2**k
            for a in range(k + 1):
                cell = np.floor(sx[0, :n] * 2**a) * 2 ** (k - a) + np.floor(
                    sy[0, :n] * 2 ** (k - a)
                )
                assert len(set(cell.tolist())) == n, (seed, r, c, k, a)


def test_samples_depend_only_on_seed_pixel_and_index():
    """Any split into batches, any set of pixels asked for together: the same positions; other
    pixels and seeds get other (scrambled) positions."""
    rows, cols = np.array([0, 3, 3, 9]), np.array([0, 1, 2, 9])
    whole = progressive_offsets(0, rows, cols, 0, 16)
    parts = [progressive_offsets(0, rows, cols, a, n) for a, n in ((0, 4), (4, 4), (8, 8))]
    for axis in (0, 1):
        np.testing.assert_array_equal(np.concatenate([p[axis] for p in parts], axis=1), whole[axis])
    alone = progressive_offsets(0, rows[2:3], cols[2:3], 0, 16)
    np.testing.assert_array_equal(alone[0][0], whole[0][2])
    assert not np.array_equal(whole[0][1], whole[0][2])
    assert not np.array_equal(progressive_offsets(1, rows, cols, 0, 16)[0], whole[0])


# -- adaptive sampling ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def adaptive_world() -> World:
    return World(load_scene(adaptive_doc()))


@pytest.fixture(scope="module")
def adaptive_image(adaptive_world) -> np.ndarray:
    return render_image(adaptive_world, tile_size=64)


def test_adaptive_is_bit_identical_whatever_the_tiling(adaptive_world, adaptive_image):
    """Neighbour contrast across a tile border comes from the border's own first pass, so every
    tiling, a lone tile and two processes give the same bits."""
    assert np.isfinite(adaptive_image).all()
    for size in (1, 5, 13):
        np.testing.assert_array_equal(render_image(adaptive_world, tile_size=size),
                                      adaptive_image)  # fmt: skip
    np.testing.assert_array_equal(render_tile(adaptive_world, (7, 3, 29, 20)),
                                  adaptive_image[3:20, 7:29])  # fmt: skip
    par, _ = render_parallel(adaptive_world.scene, tile_size=8, workers=2)
    np.testing.assert_array_equal(par, adaptive_image)


def test_stopping_rule(adaptive_world, adaptive_image):
    """Every pixel's count follows the rule, recomputed here from its samples (sample_sums): counts
    are min_spp · 2^k (≤ max_spp); a pixel stopped below max_spp has estimate ≤ τ; a pixel with
    more than min_spp had estimate > τ one round before. The estimate is spread/n, and after the
    first pass max(spread, contrast)/min_spp with the contrast from its neighbours' first passes.
    Pixel values are the mean of their samples (1e-6: the rounds add their sums in another
    order than one sequential sum, ~1e-16 relative, then float32)."""
    w = adaptive_world
    m, top, tau = 4, 32, 0.02
    spp = np.zeros((w.height, w.width), np.int64)
    img = render_tile_adaptive(w, Rect(0, 0, w.width, w.height), new_stats(), m, top, tau, spp)
    np.testing.assert_array_equal(img, adaptive_image)
    rows, cols = np.divmod(np.arange(w.width * w.height), w.width)
    s1, _ = sample_sums(w, rows, cols, 0, m, new_stats())
    padded = np.pad((s1 / m).reshape(w.height, w.width, 3), ((1, 1), (1, 1), (0, 0)), "edge")
    contrast = neighbour_contrast(padded).ravel()
    n = spp.ravel()
    assert set(n.tolist()) <= {4, 8, 16, 32} and (n == m).any() and (n == top).any()

    def estimate(k: np.ndarray, idx: np.ndarray) -> np.ndarray:
        t1, t2 = sample_sums(w, rows[idx], cols[idx], 0, int(k), new_stats())
        e = spread(t1, t2, np.full(idx.size, k)) / k
        return np.maximum(e, contrast[idx] / m) if k == m else e

    for k in (4, 8, 16, 32):
        idx = np.flatnonzero(n == k)
        if idx.size == 0:
            continue
        if k < top:
            assert (estimate(k, idx) <= tau).all(), k
        if k > m:
            assert (estimate(k // 2, idx) > tau).all(), k
        t1, _ = sample_sums(w, rows[idx], cols[idx], 0, k, new_stats())
        np.testing.assert_allclose(img.reshape(-1, 3)[idx], t1 / k, rtol=0, atol=1e-6)


def test_flat_image_costs_min_spp_plus_the_tile_borders():
    """A 10 x 8 image of background only: no pixel varies, so every pixel keeps its 4 first
    samples and is exactly the background. Eye rays: 4 per pixel of each tile grown by one pixel
    inside the image: one tile = 320; 4 x 4 tiles grow to (5 + 6 + 3) x (5 + 5) = 140 pixels."""
    doc = one_scene([], {}, width=10, height=8)
    doc["image"]["adaptive"] = {"min_spp": 4, "max_spp": 64, "threshold": 0.001}
    world = World(load_scene(doc))
    for tile, eye in ((64, 320), (4, 560)):
        stats = new_stats()
        img = render_image(world, tile_size=tile, stats=stats)
        assert stats == {"eye": eye, "shadow": 0, "reflected": 0, "refracted": 0}
        np.testing.assert_array_equal(img, np.broadcast_to(np.float32(BG), img.shape))


def test_threshold_zero_and_equal_counts_sample_every_pixel_fully():
    """threshold 0: every pixel gets max_spp samples (no border pass is needed: eye rays are
    exactly 16 per pixel); min_spp = max_spp: the same, in one pass; both are the mean of the
    pixel's first 16 progressive samples (1e-6: round sums added in another order, float32)."""
    doc = adaptive_doc(16, 12, min_spp=4, max_spp=16, threshold=0)
    world = World(load_scene(doc))
    stats = new_stats()
    a = render_image(world, tile_size=8, stats=stats)
    assert stats["eye"] == 16 * 16 * 12
    b = render_image(World(load_scene(adaptive_doc(16, 12, min_spp=16, max_spp=16))))
    rows, cols = np.divmod(np.arange(16 * 12), 16)
    t1, _ = sample_sums(world, rows, cols, 0, 16, new_stats())
    np.testing.assert_allclose(a.reshape(-1, 3), t1 / 16, rtol=0, atol=1e-6)
    np.testing.assert_allclose(b.reshape(-1, 3), t1 / 16, rtol=0, atol=1e-6)


def test_adaptive_spends_where_the_image_varies(adaptive_world):
    """The feature scene: background pixels with uniform neighbourhoods stay at min_spp; edge
    pixels get more; the whole costs less than max_spp everywhere."""
    w = adaptive_world
    spp = np.zeros((w.height, w.width), np.int64)
    stats = new_stats()
    render_tile_adaptive(w, Rect(0, 0, w.width, w.height), stats, 4, 32, 0.02, spp)
    assert spp[0, 0] == 4 and spp.max() == 32
    assert stats["eye"] == spp.sum() < 32 * spp.size / 2


# -- adaptive depth ------------------------------------------------------------------------------
MW, MH = 5, 3
MIRROR = {"color": [0.5, 0.25, 1.0], "ka": 0.2, "kd": 0.3, "kr": 0.5}


def mirrors(max_depth: int, min_weight: float | None = None) -> World:
    """The eye between two facing mirror planes z = ±1 (kr 0.5), light at the origin: every ray
    hits a mirror, every hit sees the light, and the k-th reflected ray has weight 0.5^k."""
    doc = one_scene(
        [{"type": "plane", "point": [0, 0, -1], "normal": [0, 0, 1], "material": "m"},
         {"type": "plane", "point": [0, 0, 1], "normal": [0, 0, -1], "material": "m"}],
        {"m": MIRROR}, lights=[{"type": "point", "position": [0, 0, 0]}],
        camera={"eye": [0, 0, 0.5], "look_at": [0, 0, -1], "up": [0, 1, 0], "fov_y_deg": 40},
        width=MW, height=MH, max_depth=max_depth,
    )  # fmt: skip
    if min_weight is not None:
        doc["image"]["min_weight"] = min_weight
    return World(load_scene(doc))


@pytest.mark.parametrize(
    ("min_weight", "levels"),
    [(None, 3), (0.0, 3), (0.1, 3), (0.125, 3), (0.2, 2), (0.25, 2), (0.2500001, 1), (0.6, 0)],
)
def test_min_weight_stops_light_rays(min_weight, levels):
    """max_depth 3: reflected rays of weight 0.5, 0.25, 0.125 are spawned while weight ≥
    min_weight ("levels" of them per pixel), each hit casting one shadow ray; the centre pixel
    (looking along the axis, N·L = 1) is local·Σ 0.5^k over the levels traced (1e-6: float32).
    min_weight 0 or absent is the default path: weights are not even compared."""
    stats = new_stats()
    img = render_tile(mirrors(3, min_weight), (0, 0, MW, MH), stats)
    n = MW * MH
    assert stats == {"eye": n, "shadow": n * (levels + 1), "reflected": n * levels, "refracted": 0}
    local = (MIRROR["ka"] + MIRROR["kd"]) * np.array(MIRROR["color"])
    expected = local * sum(0.5**k for k in range(levels + 1))
    np.testing.assert_allclose(img[MH // 2, MW // 2], expected, rtol=0, atol=1e-6)


def test_min_weight_zero_is_bit_identical_to_the_default():
    a = render_image(World(load_scene(feature_scene(24, 18))))
    doc = feature_scene(24, 18)
    doc["image"]["min_weight"] = 0.0
    np.testing.assert_array_equal(render_image(World(load_scene(doc))), a)


def test_min_weight_only_removes_terms():
    """The feature scene at depth 5 with min_weight 0, 0.01, 0.1, 0.5: a ray traced at a larger
    min_weight is traced at every smaller one (its weight and its parents' are the same), so each
    step removes non-negative terms: no pixel gets brighter (1e-6: float32 rounding of the
    remaining sums) and no ray count grows; eye rays never change."""
    last_img, last, first = None, None, None
    for w in (0.0, 0.01, 0.1, 0.5):
        doc = feature_scene(24, 18)
        doc["image"]["min_weight"] = w
        stats = new_stats()
        img = render_image(World(load_scene(doc)), stats=stats)
        assert np.isfinite(img).all()
        if last is not None:
            assert (img <= last_img + 1e-6).all()
            assert stats["eye"] == last["eye"]
            assert all(stats[k] <= last[k] for k in ("shadow", "reflected", "refracted"))
        last_img, last, first = img, stats, first or stats
    assert last["reflected"] + last["refracted"] < first["reflected"] + first["refracted"]


# -- only the rays a material needs --------------------------------------------------------------
def pixel_rays(width: int, height: int, eye, look_at, fov: float) -> np.ndarray:
    """Unit directions (h·w, 3) of the pixel-centre rays, from the scene-v1 formulas."""
    eye, look_at = np.asarray(eye, float), np.asarray(look_at, float)
    n = (eye - look_at) / np.linalg.norm(eye - look_at)
    u = np.cross([0.0, 1.0, 0.0], n)
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    hh = math.tan(math.radians(fov) / 2)
    ww = hh * width / height
    r, c = np.divmod(np.arange(width * height), width)
    a = -ww + 2 * ww * (c + 0.5) / width
    b = hh - 2 * hh * (r + 0.5) / height
    d = a[:, None] * u + b[:, None] * v - n
    return d / np.linalg.norm(d, axis=1)[:, None]


def line_distance(eye, d: np.ndarray) -> np.ndarray:
    """Distance from the origin to each line eye + t·d (unit d)."""
    e = np.asarray(eye, float)
    return np.linalg.norm(e - (d @ e)[:, None] * d, axis=1)


def sphere_doc(material: dict, eye, look_at, fov: float, depth: int, w=31, h=23) -> dict:
    return one_scene([{"type": "sphere", "center": [0, 0, 0], "radius": 1, "material": "m"}],
                     {"m": material}, lights=[{"type": "point", "position": [2, 3, 6]}],
                     camera={"eye": list(eye), "look_at": list(look_at), "up": [0, 1, 0],
                             "fov_y_deg": fov}, width=w, height=h, max_depth=depth)  # fmt: skip


OUTSIDE = ((0.0, 0.0, 4.0), (0.0, 0.0, 0.0), 40.0)


def sphere_hits() -> int:
    """Pixel-centre rays of OUTSIDE that hit the unit sphere (none within 1e-6 of tangent)."""
    rho = line_distance(OUTSIDE[0], pixel_rays(31, 23, *OUTSIDE))
    assert np.abs(rho - 1.0).min() > 1e-6
    return int((rho < 1.0).sum())


@pytest.mark.parametrize("depth", [1, 3])
def test_kt_zero_spawns_no_refracted_ray(depth):
    """A reflective sphere with ior 1.5 but kt = 0, kd = ks = 0: one reflected ray per hit (it
    leaves the convex sphere and meets nothing), no refracted ray, no shadow ray."""
    mat = {"color": [1, 1, 1], "ka": 0.1, "kd": 0, "ks": 0, "kr": 0.5, "kt": 0, "ior": 1.5}
    stats = new_stats()
    render_image(World(load_scene(sphere_doc(mat, *OUTSIDE, depth))), stats=stats)
    hits = sphere_hits()
    assert hits > 100
    assert stats == {"eye": 31 * 23, "shadow": 0, "reflected": hits, "refracted": 0}


@pytest.mark.parametrize("depth", [1, 2, 5])
def test_glass_sphere_refracted_rays_per_level(depth):
    """kr = 0, kt = 1, ka = kd = ks = 0: each hit pixel spawns one refracted ray in (level 1),
    which meets the far side from inside and spawns one out (level 2; a ray entering a sphere
    cannot be totally reflected on the way out: its exit angle equals its entry angle), which
    meets nothing: refracted = hits·min(depth, 2), nothing else. Pixel values: at depth 1 the
    inner hit is the last level (local = 0): black; from depth 2 on, the background exactly."""
    mat = {"color": [1, 1, 1], "ka": 0, "kd": 0, "ks": 0, "kr": 0, "kt": 1, "ior": 1.5}
    stats = new_stats()
    img = render_image(World(load_scene(sphere_doc(mat, *OUTSIDE, depth))), stats=stats)
    hits = sphere_hits()
    assert stats == {"eye": 31 * 23, "shadow": 0, "reflected": 0,
                     "refracted": hits * min(depth, 2)}  # fmt: skip
    np.testing.assert_array_equal(img[11, 15], [0, 0, 0] if depth == 1 else np.float32(BG))


@pytest.mark.parametrize("depth", [1, 4])
def test_total_internal_reflection_counts_as_refracted(depth):
    """The eye inside a glass sphere (0.8 from its centre), kr = 0, kt = 1, ka = 0.1: every eye
    ray hits the inside; one whose line passes more than r/ior = 2/3 from the centre is totally
    reflected, and keeps that distance (so that angle) at every bounce: trapped. The others leave
    through their first hit. So refracted = N + (depth − 1)·T for the T trapped rays, all of them
    counted as refracted (the kt term's ray); pixels: 0.1 + background for the leaving ones,
    0.1·(depth + 1) for the trapped ones (1e-6: float32)."""
    mat = {"color": [1, 1, 1], "ka": 0.1, "kd": 0, "ks": 0, "kr": 0, "kt": 1, "ior": 1.5}
    eye, look, fov = (0.8, 0.0, 0.0), (0.8, 0.0, -1.0), 100.0
    rho = line_distance(eye, pixel_rays(31, 23, eye, look, fov))
    assert np.abs(rho - 1 / 1.5).min() > 1e-6
    trapped = rho > 1 / 1.5
    n = 31 * 23
    assert 50 < trapped.sum() < n - 50
    stats = new_stats()
    img = render_image(World(load_scene(sphere_doc(mat, eye, look, fov, depth))), stats=stats)
    assert stats == {"eye": n, "shadow": 0, "reflected": 0,
                     "refracted": n + (depth - 1) * int(trapped.sum())}  # fmt: skip
    expected = np.where(trapped[:, None], 0.1 * (depth + 1), 0.1 + np.array(BG))
    np.testing.assert_allclose(img.reshape(-1, 3), expected, rtol=0, atol=1e-6)
