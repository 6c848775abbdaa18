"""Tiles: half-open pixel rectangles of the image, in row-major order."""

from __future__ import annotations

from dataclasses import dataclass

from .sampling import BATCH_SAMPLES


@dataclass(frozen=True)
class Rect:
    """Pixels x0 <= column < x1, y0 <= row < y1 (row 0 at the top)."""

    x0: int
    y0: int
    x1: int
    y1: int

    @property
    def width(self) -> int:
        return self.x1 - self.x0

    @property
    def height(self) -> int:
        return self.y1 - self.y0

    @property
    def size(self) -> int:
        return self.width * self.height

    def __iter__(self):
        """x0, y0, x1, y1: a Rect unpacks like the tuple it is made from."""
        return iter((self.x0, self.y0, self.x1, self.y1))


def as_rect(rect: Rect | tuple[int, int, int, int]) -> Rect:
    return rect if isinstance(rect, Rect) else Rect(*map(int, rect))


def tile_grid(width: int, height: int, tile_size: int) -> list[Rect]:
    """The image cut into tile_size × tile_size tiles (smaller at the right and bottom edges)."""
    if tile_size < 1:
        raise ValueError(f"tile_size must be >= 1, got {tile_size}")
    return [
        Rect(x, y, min(x + tile_size, width), min(y + tile_size, height))
        for y in range(0, height, tile_size)
        for x in range(0, width, tile_size)
    ]


def auto_tile_size(width: int, height: int, spp: int, workers: int) -> int:
    """`rayfarm render`'s default tile edge: 64, or 128 where 64x64 tiles would hold fewer than
    BATCH_SAMPLES camera rays (spp < 4) and the image still makes >= 4 tiles per worker. Measured
    at 512x512, spp 1, 2 workers: rings_s7 4.01 -> 3.41 s, balls_s4 1.80 -> 1.47 s."""
    if 64 * 64 * spp >= BATCH_SAMPLES:
        return 64
    tiles_128 = -(-width // 128) * -(-height // 128)
    return 128 if tiles_128 >= 4 * workers else 64
