"""Images from tiles: stitching committed tile pixels, the job's files on disk, preview PNGs.

Tile pixels in Redis are decoded by `worker.queue.decode_pixels`, the tiles numbered as
`tracer.tiles.tile_grid` numbers them.
"""

from __future__ import annotations

import re
import tempfile
from pathlib import Path

import numpy as np

from tracer.imageio import write_image
from tracer.tiles import tile_grid
from worker.queue import decode_pixels

FORMATS = {"png": "image/png", "exr": "image/x-exr"}
_SAFE_ID = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def job_dir(data_dir: Path, job: str) -> Path:
    """data_dir/jobs/{job}; the id must be a plain name (it becomes a folder)."""
    if not _SAFE_ID.match(job):
        raise ValueError(f"job id {job!r} cannot name a folder")
    return Path(data_dir) / "jobs" / job


def image_path(data_dir: Path, job: str, fmt: str) -> Path:
    return job_dir(data_dir, job) / f"image.{fmt}"


def checkerboard(width: int, height: int, cell: int = 8) -> np.ndarray:
    """A dark grey checkerboard (linear float32) showing where no tile is rendered yet."""
    y, x = np.mgrid[0:height, 0:width]
    dark = ((x // cell + y // cell) % 2).astype(np.float32)
    grey = 0.004 + 0.006 * dark
    return np.repeat(grey[:, :, None], 3, axis=2).astype(np.float32)


def stitch(
    width: int,
    height: int,
    tile_size: int,
    pixels: dict[int, bytes],
    canvas: np.ndarray | None = None,
) -> np.ndarray:
    """Paste every tile in `pixels` into a (height, width, 3) float32 image (default black).
    Raises ValueError for an unknown tile index or a buffer of the wrong size."""
    img = np.zeros((height, width, 3), np.float32) if canvas is None else canvas
    rects = tile_grid(width, height, tile_size)
    for index, data in pixels.items():
        if not 0 <= index < len(rects):
            raise ValueError(f"tile {index} is outside the {len(rects)}-tile grid")
        r = rects[index]
        try:
            img[r.y0 : r.y1, r.x0 : r.x1] = decode_pixels(data, r)
        except ValueError as exc:
            raise ValueError(f"tile {index}: {exc}") from None
    return img


def encode_png(rgb: np.ndarray) -> bytes:
    """The image as an 8-bit sRGB PNG file's bytes (through tracer.imageio.write_image)."""
    with tempfile.TemporaryDirectory(prefix="rayfarm-png-") as tmp:
        path = Path(tmp) / "image.png"
        write_image(path, rgb)
        return path.read_bytes()


def preview_png(width: int, height: int, tile_size: int, pixels: dict[int, bytes]) -> bytes:
    """The tiles rendered so far on a checkerboard, as PNG bytes."""
    return encode_png(stitch(width, height, tile_size, pixels, checkerboard(width, height)))
