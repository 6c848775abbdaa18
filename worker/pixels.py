"""Tile pixels as the farm stores them (rf:job:{id}:pixels, worker/queue.py): the one codec.

A tile's (h, w, 3) linear RGB is little-endian float32, row-major: 12 bytes a pixel. The worker
encodes, the assembler and the previews decode; both check the size against the tile's rectangle.

A progressive job's tile between passes (tracer.progressive.Samples) is its pixels as above, its
samples per pixel (rf:job:{id}:spp: little-endian uint32, row-major; the convergence map) and
its state (rf:job:{id}:state: msgpack of `done` and the live pixels' indices and float64 sums, the
sums' bytes exact, so the next pass continues bit for bit).
"""

from __future__ import annotations

import msgpack
import numpy as np

from tracer.passes import Samples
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


def encode_spp(spp: np.ndarray, rect: Rect | tuple[int, int, int, int]) -> bytes:
    r = as_rect(rect)
    if np.shape(spp) != (r.height, r.width):
        raise ValueError(f"samples per pixel of shape {np.shape(spp)} for the {_where(r)}")
    return np.ascontiguousarray(spp, dtype="<u4").tobytes()


def decode_spp(data: bytes, rect: Rect | tuple[int, int, int, int]) -> np.ndarray:
    """The (h, w) uint32 samples per pixel of a stored tile."""
    r = as_rect(rect)
    if len(data) != 4 * r.size:
        raise ValueError(f"{len(data)} bytes of samples per pixel for the {_where(r)}, expected "
                         f"{4 * r.size}")  # fmt: skip
    return np.frombuffer(data, dtype="<u4").reshape(r.height, r.width)


def encode_state(state: Samples) -> bytes:
    """What a progressive tile's next pass needs besides its pixels and spp (b"": nothing, the
    tile is finished). After an adaptive tile's sample 0 the sums of squares are the sums
    squared, bit for bit, and every pixel is live: neither is stored (the state's half and the
    live list; rebuilt exactly by decode_state)."""
    if not state.live.size:
        return b""
    size = state.pixels.shape[0] * state.pixels.shape[1]
    every = state.live.size == size and bool((state.live == np.arange(size)).all())
    squares = state.total2 is not None and np.array_equal(state.total2, state.total * state.total)
    t2 = None if state.total2 is None or squares else state.total2
    return msgpack.packb({
        "done": int(state.done),
        "live": None if every else np.ascontiguousarray(state.live, "<i4").tobytes(),
        "total": np.ascontiguousarray(state.total, "<f8").tobytes(),
        "total2": None if t2 is None else np.ascontiguousarray(t2, "<f8").tobytes(),
        "squares": squares,
    }, use_bin_type=True)  # fmt: skip


def decode_state(state: bytes, pixels: bytes, spp: bytes,
                 rect: Rect | tuple[int, int, int, int]) -> Samples:  # fmt: skip
    """A progressive tile as the pass before left it. Raises ValueError for bytes that do not
    make one of this rectangle."""
    r = as_rect(rect)
    try:
        f = msgpack.unpackb(state, raw=False)
        done = int(f["done"])
        live = (np.arange(r.size) if f["live"] is None
                else np.frombuffer(f["live"], "<i4").astype(np.int64))  # fmt: skip
        total = np.frombuffer(f["total"], "<f8").reshape(-1, 3)
        total2 = None if f["total2"] is None else np.frombuffer(f["total2"], "<f8").reshape(-1, 3)
        if f.get("squares"):
            total2 = total * total
    except (ValueError, KeyError, TypeError, msgpack.UnpackException) as exc:
        raise ValueError(f"a progressive tile's state that does not decode ({exc})") from None
    if (
        len(total) != live.size
        or (total2 is not None and len(total2) != live.size)
        or (live.size and not (0 <= live.min() and live.max() < r.size))
        or done < 1
    ):
        raise ValueError(f"a progressive tile's state that does not fit the {_where(r)}")
    return Samples(
        done,
        live,
        total.copy(),
        None if total2 is None else total2.copy(),
        decode_pixels(pixels, r).copy(),
        decode_spp(spp, r).astype(np.int64),
    )


def _where(r: Rect) -> str:
    return f"{r.width}x{r.height} tile at ({r.x0}, {r.y0})"
