"""Adaptive sampling: a few samples in every pixel, more where the image needs them.

``image.adaptive = {"min_spp": m, "max_spp": M, "threshold": τ}`` (tracer.scene.Adaptive):

1. First pass: m samples in every pixel of the tile *and of a one-pixel border around it* (clipped
   to the image). Sample j of pixel (r, c) sits at the j-th point of an Owen-scrambled 2-D Sobol'
   sequence scrambled by (seed, r, c) (sampling.progressive_offsets), so it is the same sample
   whichever tile traces it, and any first 2^k samples of a pixel are stratified.
2. Each pixel's error estimate after n samples is ``e = s / n``, s the largest of the R, G, B
   sample standard deviations (unbiased, linear RGB). 1/n and not the 1/sqrt(n) of independent
   samples: the samples are stratified, and the RMSE of an Owen-scrambled net falls as n^-0.75
   across an edge and as n^-1.5 where the pixel is smooth (Owen 1997). Measured on the demo scene
   (docs/accuracy.md), 1/n needs within 5 % of the fewest rays for a given RMSE among the
   exponents 0.5 ... 1.5 tried.
   After the first pass only, the contrast with its eight neighbours' first-pass means,
   ``k = max over neighbours and channels of |mean_p − mean_q|``, counts too: ``e = max(s, k) / m``.
   This catches pixels whose m samples all agree although an edge or a thin feature next to them
   may cross them. The border pass is what makes k the same whatever the tiling.
3. Rounds: every pixel with e > τ and n < M gets n more samples (n doubles, capped at M:
   m, 2m, 4m, ... M); e is recomputed from its own samples only, until no pixel is left.

The pixel value is the plain mean of all its samples, added in sample order, so each pixel
depends only on the scene, its own samples and its neighbours' first passes: the image is
bit-identical whatever the tile size, order or process count. τ = 0 samples every pixel to M.
The border pixels' first passes are traced (and counted as eye rays) by each tile that needs
them: a 64x64 tile traces 66x66 first passes (+6 % of the first pass). With min_spp = max_spp or
τ = 0 no pixel's count depends on the contrast, and no border is traced.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .passes import Samples
from .sampling import BATCH_SAMPLES, progressive_offsets
from .tiles import Rect
from .whitted import trace_camera
from .world import World


class RenderStopped(Exception):
    """A render given `should_stop` was told to stop (between two batches of samples)."""


def check_stop(should_stop: Callable[[], bool] | None) -> None:
    """Raise RenderStopped if should_stop says so; it changes nothing else."""
    if should_stop is not None and should_stop():
        raise RenderStopped("render stopped")


def sample_sums(
    world: World,
    rows: np.ndarray,
    cols: np.ndarray,
    first: int,
    count: int,
    stats: dict,
    should_stop: Callable[[], bool] | None = None,
    init: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(Σ rgb, Σ rgb²), float64 (k, 3) each, of samples first .. first+count−1 of the k pixels
    (rows, cols) (k,), summed in sample order. `init`, the sums of samples 0 .. first−1, makes
    the sums carry on from them (the additions render_tile's one go makes, in its order).
    `should_stop` is asked before each batch."""
    k = rows.size
    total = np.zeros((k, 3))
    total2 = np.zeros((k, 3))
    step = max(1, BATCH_SAMPLES // count)
    for a in range(0, k, step):
        check_stop(should_stop)
        r, c = rows[a : a + step], cols[a : a + step]
        sx, sy = progressive_offsets(world.seed, r, c, first, count)
        rgb = trace_camera(world, r, c, sx, sy, stats).reshape(len(r), count, 3)
        if init is None:
            acc = rgb[:, 0].copy()
            acc2 = rgb[:, 0] * rgb[:, 0]
            js = range(1, count)
        else:
            acc, acc2 = init[0][a : a + step].copy(), init[1][a : a + step].copy()
            js = range(count)
        for j in js:  # a fixed order of additions per pixel
            acc += rgb[:, j]
            acc2 += rgb[:, j] * rgb[:, j]
        total[a : a + step] = acc
        total2[a : a + step] = acc2
    return total, total2


def spread(total: np.ndarray, total2: np.ndarray, n: np.ndarray) -> np.ndarray:
    """max over channels of the unbiased sample standard deviation, (k,), from the sums (k, 3) of
    n (k,) >= 2 samples."""
    nn = n.astype(np.float64)[:, None]
    var = np.maximum(0.0, (total2 - total * total / nn) / (nn - 1.0))
    return np.sqrt(var.max(axis=1))


def neighbour_contrast(means: np.ndarray) -> np.ndarray:
    """max over the 8 neighbours and the channels of |means[p] − means[q]|, (h−2, w−2) for the
    inner pixels of a (h, w, 3) grid; a neighbour outside the grid (padded by replication, i.e.
    outside the image) contributes 0."""
    h, w = means.shape[:2]
    inner = means[1 : h - 1, 1 : w - 1]
    out = np.zeros(inner.shape[:2])
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dy or dx:
                q = means[1 + dy : h - 1 + dy, 1 + dx : w - 1 + dx]
                out = np.maximum(out, np.abs(inner - q).max(axis=2))
    return out


def adaptive_first(
    world: World,
    rect: Rect,
    stats: dict,
    min_spp: int,
    max_spp: int,
    threshold: float,
    should_stop: Callable[[], bool] | None = None,
    start: Samples | None = None,
) -> Samples:
    """The first pass (module docstring, 1 and 2): min_spp samples in every pixel of rect.
    `start`, the tile after its sample 0 (adaptive_zero), makes it trace the others only."""
    if not 2 <= min_spp <= max_spp:
        raise ValueError(f"need 2 <= min_spp <= max_spp, got {min_spp}, {max_spp}")
    gx0, gy0, gx1, gy1 = first_pass_rect(world, rect, min_spp, max_spp, threshold)
    b = 1 if min_spp < max_spp and threshold > 0.0 else 0  # first_pass_rect's border
    gw, gh = gx1 - gx0, gy1 - gy0
    grows, gcols = np.divmod(np.arange(gw * gh), gw)
    inner = ((np.arange(rect.height)[:, None] + rect.y0 - gy0) * gw
             + (np.arange(rect.width)[None, :] + rect.x0 - gx0)).ravel()  # fmt: skip
    if start is None:
        s1, s2 = sample_sums(world, grows + gy0, gcols + gx0, 0, min_spp, stats, should_stop)
    else:  # the tile's own pixels carry on from sample 1, the border is traced whole
        s1, s2 = np.empty((gw * gh, 3)), np.empty((gw * gh, 3))
        s1[inner], s2[inner] = sample_sums(world, grows[inner] + gy0, gcols[inner] + gx0, 1,
                                           min_spp - 1, stats, should_stop,
                                           (start.total, start.total2))  # fmt: skip
        border = np.setdiff1d(np.arange(gw * gh), inner)
        if border.size:
            s1[border], s2[border] = sample_sums(world, grows[border] + gy0,
                                                 gcols[border] + gx0, 0, min_spp, stats,
                                                 should_stop)  # fmt: skip
    means = (s1 / min_spp).reshape(gh, gw, 3)
    if b:
        # pad by replication where the grown rectangle stops at the image's edge (no neighbour)
        pad = ((rect.y0 - gy0 == 0) * 1, (gy1 - rect.y1 == 0) * 1)
        padw = ((rect.x0 - gx0 == 0) * 1, (gx1 - rect.x1 == 0) * 1)
        means = np.pad(means, (pad, padw, (0, 0)), mode="edge")
        contrast = neighbour_contrast(means).ravel()  # (h·w,) for the tile's own pixels
    else:
        contrast = np.zeros(rect.size)
    total, total2 = s1[inner], s2[inner]
    n = np.full(rect.size, min_spp, np.int64)
    err = np.maximum(spread(total, total2, n), contrast) / min_spp
    if threshold == 0.0:  # every pixel to max_spp, whatever its estimate (even 0)
        err = np.full(rect.size, np.inf)
    live = np.flatnonzero((err > threshold) & (n < max_spp))
    pixels = (total / n[:, None]).astype(np.float32).reshape(rect.height, rect.width, 3)
    spp = n.reshape(rect.height, rect.width)
    return Samples(min_spp, live, total[live], total2[live], pixels, spp)


def first_pass_rect(world: World, rect: Rect, min_spp: int, max_spp: int,
                    threshold: float) -> tuple[int, int, int, int]:  # fmt: skip
    """(x0, y0, x1, y1) the first pass traces: the tile and its one-pixel border (the border only
    where the image is, and only if a pixel can be refined: with min_spp = max_spp or threshold
    0 the contrast decides nothing)."""
    b = 1 if min_spp < max_spp and threshold > 0.0 else 0
    return (max(rect.x0 - b, 0), max(rect.y0 - b, 0), min(rect.x1 + b, world.width),
            min(rect.y1 + b, world.height))  # fmt: skip


def adaptive_zero(
    world: World, rect: Rect, stats: dict, should_stop: Callable[[], bool] | None = None
) -> Samples:
    """Sample 0 of every pixel of rect and nothing else (a progressive job's first pass: the
    whole frame at one sample a pixel); adaptive_first(start=...) goes on from it."""
    rows = np.repeat(np.arange(rect.y0, rect.y1), rect.width)
    cols = np.tile(np.arange(rect.x0, rect.x1), rect.height)
    s1, s2 = sample_sums(world, rows, cols, 0, 1, stats, should_stop)
    pixels = s1.astype(np.float32).reshape(rect.height, rect.width, 3)
    spp = np.ones((rect.height, rect.width), np.int64)
    return Samples(1, np.arange(rect.size), s1, s2, pixels, spp)


def adaptive_round(
    world: World,
    rect: Rect,
    state: Samples,
    stats: dict,
    max_spp: int,
    threshold: float,
    should_stop: Callable[[], bool] | None = None,
) -> Samples:
    """One round (module docstring, 3): every live pixel's count doubles (capped at max_spp);
    the pixels whose estimate is still above threshold stay live."""
    live, done = state.live, state.done
    count = min(done, max_spp - done)
    rows = live // rect.width + rect.y0
    cols = live % rect.width + rect.x0
    a1, a2 = sample_sums(world, rows, cols, done, count, stats, should_stop)
    total = state.total + a1
    total2 = state.total2 + a2
    done += count
    pixels = state.pixels.copy()
    spp = state.spp.copy()
    pixels.reshape(-1, 3)[live] = (total / done).astype(np.float32)
    spp.reshape(-1)[live] = done
    err = spread(total, total2, np.full(live.size, done, np.int64)) / done
    keep = ((err > threshold) | (threshold == 0.0)) & (done < max_spp)
    return Samples(done, live[keep], total[keep], total2[keep], pixels, spp)


def render_tile_adaptive(
    world: World,
    rect: Rect,
    stats: dict,
    min_spp: int,
    max_spp: int,
    threshold: float,
    spp_map: np.ndarray | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> np.ndarray:
    """Linear RGB float32 (h, w, 3) of the pixels of rect, adaptively sampled (module docstring):
    the first pass, then rounds until no pixel is live.

    `spp_map`, when given (h, w) int, receives each pixel's sample count. `should_stop`, when
    given, is asked between batches of samples; True raises RenderStopped."""
    state = adaptive_first(world, rect, stats, min_spp, max_spp, threshold, should_stop)
    while state.live.size:
        state = adaptive_round(world, rect, state, stats, max_spp, threshold, should_stop)
    if spp_map is not None:
        spp_map[...] = state.spp
    return state.pixels
