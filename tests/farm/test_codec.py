"""What crosses Redis besides the job records: tile pixels (worker.queue's encode_pixels and
decode_pixels, the one codec of rf:job:{id}:pixels), tile rectangles (tracer.tiles.tile_grid,
which the reconciler's Lua recomputes), and the constants the Lua scripts take from Python."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from scenes import feature_scene
from service.imaging import stitch
from tracer.loading import load_scene
from tracer.passes import pass_count
from tracer.progressive import render_pass
from tracer.tiles import Rect, tile_grid
from tracer.whitted import new_stats
from tracer.world import World
from worker.pixels import decode_pixels, decode_state, encode_pixels, encode_spp, encode_state
from worker.queue import GROUP, WAKE_MAXLEN, k_tiles

WIDTH, HEIGHT, SIZE = 50, 37, 16  # a 4 x 3 grid whose right column and bottom row are clipped


def test_the_stored_bytes_are_little_endian_float32_row_major():
    """The layout queue.py documents, checked against struct, pixel by pixel."""
    rect = Rect(5, 7, 8, 9)  # 3 wide, 2 high
    pixels = np.arange(18, dtype=np.float32).reshape(2, 3, 3) * np.float32(0.25) - 1
    expected = struct.pack("<18f", *[pixels[y, x, c] for y in range(2) for x in range(3)
                                     for c in range(3)])  # fmt: skip
    assert encode_pixels(pixels, rect) == expected
    assert encode_pixels(pixels.astype(">f4"), rect) == expected  # big-endian input: same bytes
    np.testing.assert_array_equal(decode_pixels(expected, rect), pixels)


def test_a_tile_round_trips_bit_for_bit():
    """Every float32 bit pattern survives: signed zeros, subnormals, infinities, NaN payloads."""
    rect = Rect(16, 32, 32, 37)  # a clipped 16 x 5 tile
    bits = np.random.default_rng(11).integers(0, 2**32, size=(5, 16, 3), dtype=np.uint32)
    bits[0, :6, 0] = [0x00000000, 0x80000000, 0x00000001, 0x7F800000, 0xFF800000, 0x7FC00123]
    pixels = bits.view(np.float32)
    data = encode_pixels(pixels, rect)
    assert len(data) == 12 * 16 * 5
    back = decode_pixels(data, rect)
    assert back.shape == (5, 16, 3) and back.dtype == np.float32
    np.testing.assert_array_equal(back.view(np.uint32), bits)


def test_float64_pixels_are_stored_as_their_float32_rounding():
    rect = (0, 0, 2, 1)
    pixels = np.array([[[0.1, 1 / 3, 1e-50], [2.0**-149, 1e30, -0.7]]])
    back = decode_pixels(encode_pixels(pixels, rect), rect)
    np.testing.assert_array_equal(back.view(np.uint32), pixels.astype(np.float32).view(np.uint32))


@pytest.mark.parametrize("missing", [4, 12, -4])
def test_a_payload_of_the_wrong_length_is_refused_by_name(missing):
    rect = Rect(0, 16, 3, 18)  # 3 x 2: 72 bytes
    with pytest.raises(ValueError) as info:
        decode_pixels(bytes(72 - missing), rect)
    assert str(info.value) == (
        f"{72 - missing} bytes of tile pixels for the 3x2 tile at (0, 16), expected 72 "
        "(RGB float32)"
    )


def test_pixels_of_the_wrong_shape_are_refused_by_name():
    with pytest.raises(ValueError) as info:
        encode_pixels(np.zeros((3, 2, 3), np.float32), Rect(0, 16, 3, 18))
    assert str(info.value) == (
        "tile pixels of shape (3, 2, 3) for the 3x2 tile at (0, 16), expected (2, 3, 3)"
    )


def test_stitch_names_the_tile_whose_payload_is_wrong():
    rects = tile_grid(WIDTH, HEIGHT, SIZE)
    good = {t: encode_pixels(np.full((r.height, r.width, 3), t, np.float32), r)
            for t, r in enumerate(rects)}  # fmt: skip
    img = stitch(WIDTH, HEIGHT, SIZE, good)
    for t, r in enumerate(rects):
        assert (img[r.y0 : r.y1, r.x0 : r.x1] == t).all(), f"tile {t} at {r}"
    with pytest.raises(ValueError) as info:  # tile 7: the clipped right column's, 2 x 16
        stitch(WIDTH, HEIGHT, SIZE, {**good, 7: bytes(24)})
    assert str(info.value) == (
        "tile 7: 24 bytes of tile pixels for the 2x16 tile at (48, 16), expected 384 (RGB float32)"
    )


def _queued_rects(queue, job) -> dict[int, Rect]:
    out = {}
    for _entry, f in queue.r.xrange(k_tiles(job)):
        f = {
            k.decode(): int(v)
            for k, v in f.items()
            if k.decode() in ("tile", "x0", "y0", "x1", "y1")
        }
        out[f["tile"]] = Rect(f["x0"], f["y0"], f["x1"], f["y1"])
    return out


def test_the_reconciler_numbers_tiles_as_tile_grid(queue):
    """create_job queues tile_grid's rectangles; the reconciler, recomputing them in Lua for a
    lost stream, must queue the same rectangle under each missing index, clipped edges included.
    Two tiles are committed first: only the other ten come back."""
    grid = dict(enumerate(tile_grid(WIDTH, HEIGHT, SIZE)))
    assert len(grid) == 12
    job = queue.create_job("0" * 64, WIDTH, HEIGHT, SIZE)
    assert _queued_rects(queue, job) == grid
    committed = set()
    for _ in range(2):
        tile = queue.take_new("w1", [job])
        data = encode_pixels(np.zeros((tile.y1 - tile.y0, tile.x1 - tile.x0, 3)), tile.rect)
        assert queue.commit(tile, "w1", data, 0, 0.0) == "committed"
        committed.add(tile.tile)
    queue.r.delete(k_tiles(job))
    assert queue.reconcile(job) == 10
    assert _queued_rects(queue, job) == {t: r for t, r in grid.items() if t not in committed}
    assert [g["name"].decode() for g in queue.r.xinfo_groups(k_tiles(job))] == [GROUP]


def test_the_wake_list_keeps_wake_maxlen_jobs(queue):
    """The Lua takes the wake list's cap from Python: WAKE_MAXLEN + 3 one-tile jobs completing
    leave the newest WAKE_MAXLEN on rf:assemble:wake."""
    jobs = [queue.create_job("0" * 64, 2, 2, 2) for _ in range(WAKE_MAXLEN + 3)]
    for job in jobs:
        tile = queue.take_new("w1", [job])
        assert queue.commit(tile, "w1", bytes(48), 0, 0.0) == "committed"
    assert [j.decode() for j in queue.r.lrange("rf:assemble:wake", 0, -1)] == jobs[::-1][
        :WAKE_MAXLEN
    ]


@pytest.mark.parametrize("image", [{"adaptive": {"min_spp": 4, "max_spp": 32, "threshold": 0.02}},
                                   {"spp": 6}])  # fmt: skip
def test_a_progressive_tiles_state_round_trips_bit_for_bit(image):
    """Every pass's state through encode_state / decode_state (with the pixels and spp codecs)
    is the same arrays, bit for bit, and the next pass from it the same pixels; after an adaptive
    tile's sample 0 the sums of squares and the live list are not stored (rebuilt exactly)."""
    doc = feature_scene(40, 30)
    doc["image"].update(image)
    world = World(load_scene(doc))
    rect = Rect(8, 8, 24, 24)
    state = None
    for k in range(1, pass_count(world.scene.image) + 1):
        if state is not None:
            raw = encode_state(state)
            again = decode_state(raw, encode_pixels(state.pixels, rect),
                                 encode_spp(state.spp, rect), rect)  # fmt: skip
            for name in ("live", "total", "total2", "pixels", "spp"):
                a, b = getattr(state, name), getattr(again, name)
                assert (a is None and b is None) or np.array_equal(a, b), (k, name)
            if k == 2 and "adaptive" in image:  # only the sums: 256 pixels x 3 x 8 bytes
                assert len(raw) < 256 * 24 + 100
            ours = render_pass(world, rect, k, again, new_stats())
            theirs = render_pass(world, rect, k, state, new_stats())
            assert np.array_equal(ours.pixels, theirs.pixels)
            state = theirs
        else:
            state = render_pass(world, rect, k, None, new_stats())
    assert encode_state(state) == b""  # the last pass leaves nothing to carry
