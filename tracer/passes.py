"""A progressive tile's passes planned (tracer/progressive.py renders them) and its state between
two passes: light (numpy only), for the API, which plans a job's passes without a World."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Samples:
    """A tile's samples so far, between passes (tracer/progressive.py carries it from one pass
    to the next; render_tile_adaptive runs every pass at once).

    `pixels` (h, w, 3) float32 is the tile as it stands: every pixel the mean of its samples;
    `spp` (h, w) the samples of each pixel; `live` the pixels (row-major indices into the tile)
    the next pass refines, each with `done` samples, their float64 sums `total` and `total2`
    (k, 3) (sums of squares; None for a fixed-spp tile, whose pixels never stop early)."""

    done: int
    live: np.ndarray
    total: np.ndarray
    total2: np.ndarray | None
    pixels: np.ndarray
    spp: np.ndarray


def _doublings(min_spp: int, max_spp: int) -> int:
    done, rounds = min_spp, 0
    while done < max_spp:
        done += min(done, max_spp - done)
        rounds += 1
    return rounds


def fixed_bounds(spp: int) -> list[int]:
    """The sample counts after each pass of a fixed-spp tile: 1, 2, 4, ... spp."""
    out = [1]
    while out[-1] < spp:
        out.append(min(2 * out[-1], spp))
    return out


def pass_count(image) -> int:
    """The passes a progressive job of this scene's ``image`` block plans (at most: adaptive
    tiles whose pixels all settle stop early)."""
    a = image.adaptive
    if a is not None:  # sample 0, the rest of the first pass, then its rounds
        return 2 + _doublings(a.min_spp, a.max_spp)
    return len(fixed_bounds(image.spp))
