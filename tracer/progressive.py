"""Progressive rendering: a tile in passes, the whole image seen after the first, the same pixels
after the last as render_tile gives in one go.

A tile's passes are the steps render_tile takes anyway, cut where it can pause:

- ``image.adaptive`` (tracer/adaptive.py): pass 1 is the first pass (min_spp in every pixel,
  with the border's contrast), pass k > 1 is round k − 1 (the pixels still above the threshold
  double their count). Passes = 1 + the doublings from min_spp to max_spp.
- a fixed ``spp``: pass k traces samples b(k−1) .. b(k)−1 of every pixel with b = 0, 1, 2, 4,
  8, ... spp (the last capped), summed onto the sums so far in sample order.

Between passes a tile is a `Samples` (its pixels so far and what the next pass needs), which the
farm keeps in Redis (worker/pixels.py encodes it). Each pass does the float operations of
render_tile in the same order, so the image after the last pass is bit-identical to render_tile's
(tests/tracer/test_progressive.py), whatever the tiling or the machines. Samples.next_samples is
what the next pass will trace (0: the tile is finished), the farm's cost model's input.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .adaptive import (
    adaptive_first,
    adaptive_round,
    adaptive_zero,
    check_stop,
    first_pass_rect,
)
from .passes import Samples, fixed_bounds, pass_count
from .sampling import BATCH_SAMPLES, pixel_offsets
from .tiles import Rect, as_rect
from .whitted import trace_camera
from .world import World

__all__ = ["Samples", "next_samples", "pass_count", "render_pass"]


def render_pass(
    world: World,
    rect: Rect | tuple[int, int, int, int],
    pass_no: int,
    state: Samples | None,
    stats: dict,
    should_stop: Callable[[], bool] | None = None,
) -> Samples:
    """The tile after pass `pass_no` (1-based), from its state after the pass before (None for
    pass 1). A pass with nothing left to do returns the state as it is."""
    rect = as_rect(rect)
    if (pass_no == 1) != (state is None):
        raise ValueError(f"pass {pass_no} needs {'no' if pass_no == 1 else 'the'} state before it")
    a = world.scene.image.adaptive
    if a is not None:
        if state is None:
            return adaptive_zero(world, rect, stats, should_stop)
        if state.done == 1:  # the rest of the first pass (min_spp >= 2: only it has done 1)
            return adaptive_first(world, rect, stats, a.min_spp, a.max_spp, a.threshold,
                                  should_stop, state)  # fmt: skip
        if not state.live.size:
            return state
        return adaptive_round(world, rect, state, stats, a.max_spp, a.threshold, should_stop)
    bounds = fixed_bounds(world.spp)
    if pass_no > len(bounds):
        raise ValueError(f"pass {pass_no} of a tile of {len(bounds)} passes")
    first = 0 if state is None else state.done
    if first >= world.spp:
        return state
    return _fixed_pass(world, rect, state, first, bounds[pass_no - 1], stats, should_stop)


def next_samples(world: World, rect: Rect | tuple[int, int, int, int], state: Samples) -> int:
    """The samples the tile at rect will trace in its next pass (0: none, it is finished)."""
    a = world.scene.image.adaptive
    if a is not None:
        if state.done == 1:  # the first pass's other samples, and its border's
            rect = as_rect(rect)
            x0, y0, x1, y1 = first_pass_rect(world, rect, a.min_spp, a.max_spp, a.threshold)
            border = (x1 - x0) * (y1 - y0) - rect.size
            return rect.size * (a.min_spp - 1) + border * a.min_spp
        return int(state.live.size) * min(state.done, a.max_spp - state.done)
    return int(state.live.size) * (min(2 * state.done, world.spp) - state.done)


def _fixed_pass(world, rect, state, first, last, stats, should_stop) -> Samples:
    """Samples first .. last−1 of every pixel added onto the sums (render.render_tile's loop,
    cut at sample `first`: the same additions in the same order)."""
    rows, cols = np.divmod(np.arange(rect.size), rect.width)
    rows += rect.y0
    cols += rect.x0
    spp, count = world.spp, last - first
    total = np.zeros((rect.size, 3)) if state is None else state.total.copy()
    step = max(1, BATCH_SAMPLES // spp)  # render_tile's batches of pixels: the same rays
    for a in range(0, rect.size, step):
        check_stop(should_stop)
        r, c = rows[a : a + step], cols[a : a + step]
        sx, sy = pixel_offsets(world.seed, spp, r, c)
        sx, sy = np.ascontiguousarray(sx[:, first:last]), np.ascontiguousarray(sy[:, first:last])
        rgb = trace_camera(world, r, c, sx, sy, stats).reshape(len(r), count, 3)
        if state is None:
            acc = rgb[:, 0].copy()
            js = range(1, count)
        else:
            acc = total[a : a + step]
            js = range(count)
        for j in js:  # a fixed order of additions per pixel
            acc += rgb[:, j]
        total[a : a + step] = acc
    live = np.arange(rect.size) if last < spp else np.zeros(0, np.int64)
    pixels = (total / last).astype(np.float32).reshape(rect.height, rect.width, 3)
    spp_map = np.full((rect.height, rect.width), last, np.int64)
    return Samples(last, live, total if last < spp else total[live], None, pixels, spp_map)
