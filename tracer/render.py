"""render_tile: camera rays for a rectangle of pixels → samples → the tile's pixels."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .adaptive import RenderStopped, check_stop, render_tile_adaptive
from .sampling import BATCH_SAMPLES, pixel_offsets
from .tiles import Rect, as_rect, tile_grid
from .whitted import new_stats, trace_camera
from .world import World

__all__ = ["RenderStopped", "render_image", "render_tile"]


def render_tile(
    world: World,
    rect: Rect | tuple[int, int, int, int],
    stats: dict | None = None,
    should_stop: Callable[[], bool] | None = None,
):
    """Linear RGB float32 (h, w, 3) of the pixels in rect = (x0, y0, x1, y1), half-open.

    `stats`, when given, gets ray counts added (eye, shadow, reflected, refracted).
    `should_stop`, when given, is asked between batches of samples: True raises RenderStopped
    (the farm's worker aborts a tile of a cancelled job so); it never changes the pixels. With
    ``image.adaptive`` the pixels are sampled adaptively (tracer/adaptive.py), else each pixel is
    the plain mean of its ``spp`` stratified samples (tracer/sampling.py)."""
    rect = as_rect(rect)
    if not (0 <= rect.x0 < rect.x1 <= world.width and 0 <= rect.y0 < rect.y1 <= world.height):
        raise ValueError(f"{rect} is not inside the {world.width}x{world.height} image")
    stats = new_stats() if stats is None else stats
    adaptive = world.scene.image.adaptive
    if adaptive is not None:  # image.adaptive: tracer/adaptive.py
        return render_tile_adaptive(
            world, rect, stats, adaptive.min_spp, adaptive.max_spp, adaptive.threshold,
            should_stop=should_stop,
        )  # fmt: skip
    rows, cols = np.divmod(np.arange(rect.size), rect.width)
    rows += rect.y0
    cols += rect.x0
    spp = world.spp
    out = np.empty((rect.size, 3), dtype=np.float32)
    step = max(1, BATCH_SAMPLES // spp)
    for a in range(0, rect.size, step):
        check_stop(should_stop)
        r, c = rows[a : a + step], cols[a : a + step]
        sx, sy = pixel_offsets(world.seed, spp, r, c)
        rgb = trace_camera(world, r, c, sx, sy, stats).reshape(len(r), spp, 3)
        acc = rgb[:, 0].copy()
        for k in range(1, spp):  # a fixed order of additions per pixel
            acc += rgb[:, k]
        out[a : a + step] = acc / spp
    return out.reshape(rect.height, rect.width, 3)


def render_image(world: World, tile_size: int = 64, stats: dict | None = None) -> np.ndarray:
    """The whole image, tile by tile, in this process."""
    img = np.empty((world.height, world.width, 3), dtype=np.float32)
    for t in tile_grid(world.width, world.height, tile_size):
        img[t.y0 : t.y1, t.x0 : t.x1] = render_tile(world, t, stats)
    return img
