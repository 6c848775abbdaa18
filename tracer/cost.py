"""What each tile will cost, estimated before it is rendered: a cheap probe of the image.

A Whitted tile's time is close to proportional to the rays it traces (eye, shadow, reflected,
refracted: the kernel's queries plus shading per hit, each kind weighted by what it costs,
RAY_WEIGHTS), and those vary strongly across an image (sky is one ray a sample, a mirror sphere
lit by two lights five or more). The probe traces a PROBE_GRID × PROBE_GRID grid of pixel
centres in every tile (fewer in a tile that has fewer pixels) at the scene's own depth, and
counts each tile's weighted rays per probe ray; a tile's cost is that
times its pixels times the samples a pixel takes (image.spp, or adaptive min_spp: a floor, the
refinement is unknown before a pass). The farm schedules tiles most expensive first and reads
its ETA from these numbers (worker/schedule.py, service/views.py); the image never depends on them.
"""

from __future__ import annotations

import numpy as np

from .tiles import Rect
from .whitted import RAY_KINDS, new_stats, trace
from .world import World

PROBE_GRID = 3  # probe rays per tile: at most PROBE_GRID²
# what a ray of each kind costs, relative to an eye ray: fitted (least squares, per tile) on
# the compiled kernel's tile times of two scenes (bench/schedule.py's gradient scene and the
# seeds workload, 640x512, 300 and 80 tiles): a reflected or refracted ray cost 4-8 eye rays
# (eye rays and their shadow rays go to Embree as packets of 8, later bounces one by one). With
# these weights the ETA read at 25 % / 50 % of an LPT schedule's cost was off by +9/+12 % and
# -15/-5 %, against +35/+52 % and +44/-3 % with every ray counted alike.
RAY_WEIGHTS = {"eye": 1.0, "shadow": 1.0, "reflected": 6.0, "refracted": 6.0}
PROBE_CALLS = 512  # trace calls at most: a bigger job's neighbouring tiles share one


def probe_points(rect: Rect, grid: int = PROBE_GRID) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of up to grid × grid pixels spread over the tile (each a pixel's centre
    sample), the same for a tile wherever it is traced."""
    ys = np.unique(rect.y0 + (np.arange(grid) * 2 + 1) * rect.height // (2 * grid))
    xs = np.unique(rect.x0 + (np.arange(grid) * 2 + 1) * rect.width // (2 * grid))
    rows, cols = np.meshgrid(ys, xs, indexing="ij")
    return rows.ravel(), cols.ravel()


def probe_costs(world: World, rects: list[Rect], grid: int = PROBE_GRID,
                calls: int = PROBE_CALLS) -> np.ndarray:  # fmt: skip
    """Each tile's estimated cost (float64, in rays), in the order of `rects`. A call traces
    the probe rays of `group` consecutive tiles (1 unless there are more than `calls` tiles:
    a trace call's fixed cost, ~0.5 ms, is what the probe spends), which share its rays per
    probe ray. Measured on the seeds workload (320 tiles of 64²): 0.20 s."""
    a = world.scene.image.adaptive
    spp = a.min_spp if a is not None else world.spp
    group = -(-len(rects) // calls)
    out = np.empty(len(rects))
    for g in range(0, len(rects), group):
        points = [probe_points(r, grid) for r in rects[g : g + group]]
        rows = np.concatenate([p[0] for p in points])
        cols = np.concatenate([p[1] for p in points])
        half = np.full(rows.size, 0.5)
        dirs = world.camera.directions(rows, cols, half, half)
        orig = np.broadcast_to(world.camera.eye, dirs.shape).copy()
        stats = new_stats()
        trace(world, orig, dirs, stats)
        per_ray = sum(RAY_WEIGHTS[k] * stats[k] for k in RAY_KINDS) / rows.size
        for i, r in enumerate(rects[g : g + group]):
            out[g + i] = per_ray * r.size * spp
    return out
