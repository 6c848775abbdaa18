"""Progressive tiles (tracer/progressive.py): the image after the last pass is render_tile's, bit
for bit; every pass before it is a whole image of fewer samples; the planned passes and the next
pass's sample counts are exact."""

from __future__ import annotations

import numpy as np
import pytest

from scenes import feature_scene
from tracer.loading import load_scene
from tracer.passes import fixed_bounds, pass_count
from tracer.progressive import next_samples, render_pass
from tracer.render import render_tile
from tracer.tiles import Rect, tile_grid
from tracer.whitted import new_stats
from tracer.world import World


def world_of(**image) -> World:
    doc = feature_scene(40, 30)
    doc["image"].update(image)
    return World(load_scene(doc))


def passes_of(world: World, rect: Rect):
    """Every pass's state of one tile, until the pass count the scene plans."""
    states, state = [], None
    for k in range(1, pass_count(world.scene.image) + 1):
        state = render_pass(world, rect, k, state, new_stats())
        states.append(state)
    return states


@pytest.mark.parametrize(
    "image",
    [
        {"spp": 1},
        {"spp": 10},
        {"spp": 16},
        {"adaptive": {"min_spp": 4, "max_spp": 32, "threshold": 0.02}},
        {"adaptive": {"min_spp": 3, "max_spp": 20, "threshold": 0.05}},
        {"adaptive": {"min_spp": 4, "max_spp": 16, "threshold": 0.0}},
        {"adaptive": {"min_spp": 8, "max_spp": 8, "threshold": 0.02}},
    ],
)
def test_last_pass_is_render_tile_bit_for_bit(image):
    world = world_of(**image)
    for rect in tile_grid(world.width, world.height, 16):
        states = passes_of(world, rect)
        stats = new_stats()
        whole = render_tile(world, rect, stats)
        assert np.array_equal(states[-1].pixels, whole), rect
        assert states[-1].live.size == 0 and next_samples(world, rect, states[-1]) == 0


def test_rays_of_all_passes_are_render_tiles():
    """The passes trace exactly the rays of one render_tile, no more (no pass repeats one)."""
    for image in ({"spp": 10}, {"adaptive": {"min_spp": 4, "max_spp": 32, "threshold": 0.02}}):
        world = world_of(**image)
        rect = Rect(8, 8, 24, 24)
        ours, state = new_stats(), None
        for k in range(1, pass_count(world.scene.image) + 1):
            state = render_pass(world, rect, k, state, ours)
        theirs = new_stats()
        render_tile(world, rect, theirs)
        assert ours == theirs


def test_fixed_spp_passes_double_the_samples():
    assert fixed_bounds(1) == [1]
    assert fixed_bounds(10) == [1, 2, 4, 8, 10]
    assert fixed_bounds(16) == [1, 2, 4, 8, 16]
    world = world_of(spp=10)
    rect = Rect(0, 0, 8, 4)
    states = passes_of(world, rect)
    assert [s.spp.max() for s in states] == [1, 2, 4, 8, 10]
    # what each pass says the next will trace: 32 pixels x (next bound - this one)
    assert [next_samples(world, rect, s) for s in states] == [32, 64, 128, 64, 0]


def test_adaptive_passes_are_sample_zero_the_first_pass_then_its_rounds():
    world = world_of(adaptive={"min_spp": 4, "max_spp": 32, "threshold": 0.02})
    assert pass_count(world.scene.image) == 5  # 1, 4 (+ border), then 8, 16, 32
    assert pass_count(world_of(adaptive={"min_spp": 3, "max_spp": 20}).scene.image) == 5
    assert pass_count(world_of(adaptive={"min_spp": 8, "max_spp": 8}).scene.image) == 2
    rect = Rect(0, 0, 40, 30)
    states = passes_of(world, rect)
    spp_map = np.zeros((30, 40), np.int64)
    from tracer.adaptive import render_tile_adaptive

    render_tile_adaptive(world, rect, new_stats(), 4, 32, 0.02, spp_map)
    assert np.array_equal(states[-1].spp, spp_map)
    # pass 1: one sample in every pixel, the whole frame; pass 2 traces the 3 others (the
    # tile is the image: no border)
    assert (states[0].spp == 1).all() and states[0].live.size == rect.size
    assert next_samples(world, rect, states[0]) == rect.size * 3
    assert (states[1].spp == 4).all()
    for before, after in zip(states[1:], states[2:], strict=False):
        # the next pass refines exactly the live pixels, each by `done` samples
        assert next_samples(world, rect, before) == before.live.size * before.done
        grew = np.flatnonzero(after.spp.ravel() != before.spp.ravel())
        assert np.array_equal(grew, before.live)
        same = np.setdiff1d(np.arange(rect.size), before.live)
        assert np.array_equal(after.pixels.reshape(-1, 3)[same], before.pixels.reshape(-1, 3)[same])
    assert states[1].live.size > 0  # the scene refines somewhere (else the test proves nothing)


def test_the_second_pass_of_an_inner_tile_traces_its_border():
    world = world_of(adaptive={"min_spp": 4, "max_spp": 32, "threshold": 0.02})
    rect = Rect(8, 8, 24, 24)  # 16x16 inside the 40x30 image: an 18x18 first pass
    state = render_pass(world, rect, 1, None, new_stats())
    assert next_samples(world, rect, state) == 256 * 3 + (18 * 18 - 256) * 4
    stats = new_stats()
    render_pass(world, rect, 2, state, stats)
    assert stats["eye"] == 256 * 3 + (18 * 18 - 256) * 4


def test_a_pass_needs_the_state_before_it():
    world = world_of(spp=4)
    with pytest.raises(ValueError, match="pass 2 needs the state"):
        render_pass(world, Rect(0, 0, 4, 4), 2, None, new_stats())
    state = render_pass(world, Rect(0, 0, 4, 4), 1, None, new_stats())
    with pytest.raises(ValueError, match="pass 1 needs no state"):
        render_pass(world, Rect(0, 0, 4, 4), 1, state, new_stats())
