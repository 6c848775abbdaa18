"""Tile pixels as the farm stores them (rf:job:{id}:pixels, worker/queue.py): the one codec.

A tile's (h, w, 3) linear RGB is little-endian float32, row-major: 12 bytes a pixel. The worker
encodes, the assembler and the previews decode; both check the size against the tile's rectangle.
"""

from __future__ import annotations

import numpy as np

from tracer.tiles import Rect, as_rect


def encode_pixels(pixels: np.ndarray, rect: Rect | tuple[int, int, int, int]) -> bytes:
    """A rendered tile's (h, w, 3) RGB as stored: little-endian float32, row-major."""
    r = as_rect(rect)
    if np.shape(pixels) != (r.height, r.width, 3):
        raise ValueError(f"tile pixels of shape {np.shape(pixels)} for the {_where(r)}, "
                         f"expected {(r.height, r.width, 3)}")  # fmt: skip
    return np.ascontiguousarray(pixels, dtype="<f4").tobytes()


def decode_pixels(data: bytes, rect: Rect | tuple[int, int, int, int]) -> np.ndarray:
    """The (h, w, 3) float32 RGB of a stored tile (a read-only view of `data`). Raises
    ValueError when `data` is not the 12 bytes per pixel (RGB float32) the rectangle needs."""
    r = as_rect(rect)
    if len(data) != 12 * r.size:
        raise ValueError(f"{len(data)} bytes of tile pixels for the {_where(r)}, expected "
                         f"{12 * r.size} (RGB float32)")  # fmt: skip
    return np.frombuffer(data, dtype="<f4").reshape(r.height, r.width, 3)


def _where(r: Rect) -> str:
    return f"{r.width}x{r.height} tile at ({r.x0}, {r.y0})"
