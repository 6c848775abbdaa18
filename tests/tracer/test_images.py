"""Whole images: the tracer against the float64 reference, across tilings, processes and scales."""

from __future__ import annotations

import numpy as np
import pytest
import reference_tracer

from scenes import feature_scene, tracer_offsets, transformed
from tracer.loading import load_scene
from tracer.parallel import render_parallel
from tracer.render import render_image, render_tile
from tracer.world import World


@pytest.fixture(scope="module")
def doc():
    return feature_scene(64, 48)


@pytest.fixture(scope="module")
def image(doc):
    return render_image(World(load_scene(doc)), tile_size=16)


@pytest.mark.parametrize("depth", [0, 1, 2, 5])
def test_matches_float64_reference(doc, depth):
    """The same spawn offsets as ours (scenes.tracer_offsets: the float32 rule on the triangle,
    per-hit float64 ones elsewhere): the only differences left are float32 output rounding
    (≤ 6e-8 relative) and Embree's float32 triangle traversal, which is refined in float64.
    1e-6 absolute covers that with margin."""
    doc = {**doc, "image": {**doc["image"], "max_depth": depth}}
    with tracer_offsets(doc):
        ref = reference_tracer.reference_render(doc)
    img = render_image(World(load_scene(doc)), tile_size=16)
    assert np.isfinite(img).all()
    np.testing.assert_allclose(img, ref, rtol=0, atol=1e-6)


def test_spawn_offset_changes_almost_nothing(doc, image):
    """Against the reference's own offsets (1e-12 of each hit's magnitude, on the triangle too):
    the tracer's float32 offset off the triangle (2e-5 of the half-size) moves its secondary rays
    by at most that, which can only change pixels whose ray tree grazes a silhouette (a few out
    of 3072 here); every other pixel agrees to 1e-4 (specular powers up to 300 amplify the float
    differences)."""
    ref = reference_tracer.reference_render(doc)
    d = np.abs(image - ref).max(axis=2)
    assert (d > 1e-4).sum() <= 10
    assert d.mean() < 1e-4


def test_tiling_order_and_processes_do_not_change_a_bit(doc, image):
    scene = load_scene(doc)
    world = World(scene)
    for size in (1, 7, 64):
        np.testing.assert_array_equal(render_image(world, tile_size=size), image)
    # one tile rendered alone, out of order, equals the same pixels of the whole image
    np.testing.assert_array_equal(render_tile(world, (13, 5, 40, 29)), image[5:29, 13:40])
    par, stats = render_parallel(scene, tile_size=8, workers=2)
    np.testing.assert_array_equal(par, image)
    assert stats["eye"] == 64 * 48


def test_supersampling_is_tiling_invariant_and_converges(doc):
    doc4 = {**doc, "image": {**doc["image"], "spp": 9, "seed": 3}}
    world = World(load_scene(doc4))
    a = render_image(world, tile_size=64)
    np.testing.assert_array_equal(render_image(world, tile_size=5), a)
    other_seed = World(load_scene({**doc4, "image": {**doc4["image"], "seed": 4}}))
    b = render_image(other_seed, tile_size=64)
    assert not np.array_equal(a, b)  # the seed matters
    # but both estimate the same image: independent unbiased estimates differ by O(1/sqrt(spp))
    # (stratification only makes that faster), so 4x the samples must at least halve the gap,
    # and the two 9-spp images agree better with each other than with the pixel-centre image
    # (measured: 0.0124 at 9 spp, 0.0047 at 36 spp, 0.033 against the centre image)
    gap9 = np.abs(a - b).mean()
    centre = render_image(World(load_scene(doc)), tile_size=64)
    assert gap9 < np.abs(a - centre).mean()

    def at36(seed):
        return render_image(World(load_scene({**doc4, "image": {**doc4["image"], "spp": 36,
                                                                  "seed": seed}})), 64)  # fmt: skip

    assert np.abs(at36(3) - at36(4)).mean() <= 0.5 * gap9


@pytest.mark.parametrize(
    ("scale", "shift"),
    [(1e-4, (0, 0, 0)), (1e6, (0, 0, 0)), (1.0, (1e5, -1e5, 1e5)), (1e-4, (1e5, 0, 0))],
)
def test_same_image_at_any_scale(doc, image, scale, shift):
    """Geometry is traced in a normalised space, so scaling or moving the whole scene changes only
    the float64 rounding of that map (~1e-16 relative; at 1e5 offset with 1e-4 size, 1e-7 of the
    scene). The images agree to 1e-5 everywhere: no speckles, no lost contact shadows."""
    img = render_image(World(load_scene(transformed(doc, scale, shift))), tile_size=16)
    assert np.isfinite(img).all()
    d = np.abs(img - image).max(axis=2)
    assert (d > 1e-5).sum() <= 2, np.argwhere(d > 1e-5)
    assert d.mean() < 1e-6


def test_srgb8_tables_give_the_definitions_codes():
    """linear_to_srgb8's float32 tables against the definition (clamp, sRGB-encode in float64,
    round): every 251st float32 bit pattern in [0, 1], every threshold and its float32
    neighbours, and values outside [0, 1]. (All 1.07e9 float32 values in [0, 1] agreed when
    the tables were written; this samples them in ~1 s.)"""
    from tracer.imageio import _srgb8_exact, _srgb8_tables, linear_to_srgb8

    thr32 = _srgb8_tables()[0][1:256]
    x = np.concatenate([
        np.arange(0, 0x3F800001, 251, dtype=np.uint32).view(np.float32),
        thr32, np.nextafter(thr32, np.float32(-1)), np.nextafter(thr32, np.float32(2)),
        np.float32([-1e30, -0.5, -0.0, 0.0, 1.0, 1.5, 3e38, np.inf, -np.inf]),
    ])  # fmt: skip
    np.testing.assert_array_equal(linear_to_srgb8(x), _srgb8_exact(x).astype(np.uint8))
    codes = linear_to_srgb8(thr32)
    np.testing.assert_array_equal(codes, np.arange(1, 256))  # each threshold starts its code
    assert linear_to_srgb8(np.float32([np.nan]))[0] == 0
    img = np.float32([[[0.0, 0.5, 1.0]]])
    np.testing.assert_array_equal(linear_to_srgb8(img), linear_to_srgb8(img.astype(np.float64)))
