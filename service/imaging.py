"""Images from tiles: stitching committed tile pixels, the job's files on disk, preview PNGs.

Tile pixels in Redis are decoded by `worker.pixels.decode_pixels`, the tiles numbered as
`tracer.tiles.tile_grid` numbers them.
"""

from __future__ import annotations

import re
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from tracer.imageio import linear_to_srgb8, write_image
from tracer.tiles import Rect, tile_grid
from worker.pixels import decode_pixels

FORMATS = {"png": "image/png", "exr": "image/x-exr"}
_SAFE_ID = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
PREVIEW_MAX = 1024  # a preview's long side at most, pixels
BAND_ROWS = 64  # preview rows converted to 8 bits and encoded at a time


def job_dir(data_dir: Path, job: str) -> Path:
    """data_dir/jobs/{job}; the id must be a plain name (it becomes a folder)."""
    if not _SAFE_ID.match(job):
        raise ValueError(f"job id {job!r} cannot name a folder")
    return Path(data_dir) / "jobs" / job


def image_path(data_dir: Path, job: str, fmt: str) -> Path:
    return job_dir(data_dir, job) / f"image.{fmt}"


def checkerboard(width: int, height: int, cell: int = 8, y0: int = 0) -> np.ndarray:
    """A dark grey checkerboard (linear float32) showing where no tile is rendered yet (its rows
    y0..y0+height)."""
    y, x = np.mgrid[y0 : y0 + height, 0:width]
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


def stitch_band(row: list[Rect], data: list[bytes], first: int, width: int) -> np.ndarray:
    """One row of tiles (their rectangles and stored pixels; tile indices from `first`) as a
    (rows, width, 3) float32 band of the image. Raises ValueError for a buffer of the wrong
    size, naming the tile."""
    band = np.empty((row[0].height, width, 3), np.float32)
    for k, (r, buf) in enumerate(zip(row, data, strict=True)):
        try:
            band[:, r.x0 : r.x1] = decode_pixels(buf, r)
        except ValueError as exc:
            raise ValueError(f"tile {first + k}: {exc}") from None
    return band


def encode_png(rgb: np.ndarray) -> bytes:
    """The image as an 8-bit sRGB PNG file's bytes (through tracer.imageio.write_image)."""
    with tempfile.TemporaryDirectory(prefix="rayfarm-png-") as tmp:
        path = Path(tmp) / "image.png"
        write_image(path, rgb)
        return path.read_bytes()


def preview_scale(width: int, height: int, longest: int = PREVIEW_MAX) -> int:
    """The whole factor a preview shrinks the image by, so that its long side is <= longest."""
    return max(1, -(-max(width, height) // longest))


def _cuts(a: int, b: int, f: int) -> np.ndarray:
    """Where, in pixels a..b (b exclusive), each block of f pixels starts, relative to a."""
    return np.array([0] + [k * f - a for k in range(a // f + 1, (b - 1) // f + 1)], np.intp)


class Downscaler:
    """An image shrunk by a whole factor f, each pixel the mean of its f x f block (smaller at
    the right and bottom edges), fed tile by tile: only the small image's sums are held
    (24 bytes a preview pixel, plus 4 for how much of its block the tiles covered)."""

    def __init__(self, width: int, height: int, factor: int) -> None:
        self.width, self.height, self.f = width, height, factor
        self.pw, self.ph = -(-width // factor), -(-height // factor)
        self.sums = np.zeros((self.ph, self.pw, 3), np.float64)
        self.covered = np.zeros((self.ph, self.pw), np.int32)

    def add(self, rect: Rect, pixels: np.ndarray) -> None:
        """A tile's (h, w, 3) pixels at rect."""
        ys, xs = _cuts(rect.y0, rect.y1, self.f), _cuts(rect.x0, rect.x1, self.f)
        part = np.add.reduceat(pixels, ys, axis=0, dtype=np.float64)
        part = np.add.reduceat(part, xs, axis=1)
        by, bx = rect.y0 // self.f, rect.x0 // self.f
        self.sums[by : by + len(ys), bx : bx + len(xs)] += part
        heights = np.diff(ys, append=rect.height)
        widths = np.diff(xs, append=rect.width)
        self.covered[by : by + len(ys), bx : bx + len(xs)] += np.outer(heights, widths)

    def rows(self, y0: int, y1: int) -> np.ndarray:
        """Preview rows y0..y1 (linear float32); what no tile covered is the checkerboard."""
        f = self.f
        heights = np.minimum(self.height, f * np.arange(y0 + 1, y1 + 1)) - f * np.arange(y0, y1)
        widths = np.minimum(self.width, f * np.arange(1, self.pw + 1)) - f * np.arange(self.pw)
        area = np.outer(heights, widths)
        missing = (area - self.covered[y0:y1])[:, :, None]
        band = checkerboard(self.pw, y1 - y0, y0=y0) * missing
        band += self.sums[y0:y1]
        band /= area[:, :, None]
        return band.astype(np.float32)

    def png(self, band_rows: int = BAND_ROWS) -> bytes:
        """The preview as 8-bit sRGB PNG bytes, encoded band_rows at a time."""
        spec = oiio.ImageSpec(self.pw, self.ph, 3, oiio.UINT8)
        spec.attribute("oiio:ColorSpace", "sRGB")
        with tempfile.TemporaryDirectory(prefix="rayfarm-png-") as tmp:
            path = str(Path(tmp) / "preview.png")
            out = oiio.ImageOutput.create(path)
            if out is None or not out.open(path, spec):
                raise OSError(f"cannot write a preview: {oiio.geterror()}")
            try:
                for y0 in range(0, self.ph, band_rows):
                    y1 = min(self.ph, y0 + band_rows)
                    if not out.write_scanlines(y0, y1, 0, linear_to_srgb8(self.rows(y0, y1))):
                        raise OSError(f"cannot write a preview: {out.geterror()}")
            finally:
                out.close()
            return Path(path).read_bytes()


def preview_png(
    width: int,
    height: int,
    tile_size: int,
    tiles: Mapping[int, bytes] | Iterable[tuple[int, bytes | None]],
) -> bytes:
    """The tiles rendered so far on a checkerboard, as PNG bytes, at most PREVIEW_MAX pixels on
    its long side (area averages of the image's pixels; the image itself when it fits). `tiles`
    gives (index, pixels or None) one at a time, so only the one being added is decoded."""
    shrink = Downscaler(width, height, preview_scale(width, height))
    rects = tile_grid(width, height, tile_size)
    for index, data in tiles.items() if isinstance(tiles, Mapping) else tiles:
        if data is None:
            continue
        if not 0 <= index < len(rects):
            raise ValueError(f"tile {index} is outside the {len(rects)}-tile grid")
        try:
            pixels = decode_pixels(data, rects[index])
        except ValueError as exc:
            raise ValueError(f"tile {index}: {exc}") from None
        shrink.add(rects[index], pixels)
    return shrink.png()
