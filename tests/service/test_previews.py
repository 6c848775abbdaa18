"""preview.png of big jobs (audit finding 6: the preview of an 8192² job pushed the API from 297 MB
to 4.3 GB, past the 2 GiB the Kubernetes manifests give it).

The preview is at most 1024 pixels on its long side, each pixel the mean of its block of the
image, built one tile at a time from Redis. The jobs' tiles are committed straight through
`Queue` (constant pixels per tile), on a private Redis without AOF (the 8192² job is 805 MB of
pixels).
"""

from __future__ import annotations

import tempfile
import tracemalloc
from pathlib import Path

import httpx
import numpy as np
import pytest
from farm_harness import ApiServer

from service.imaging import checkerboard, preview_png, stitch
from service.previews import READ_BYTES, build_preview
from service.settings import Settings
from tracer.imageio import linear_to_srgb8, read_image
from tracer.tiles import tile_grid
from worker.pixels import encode_pixels
from worker.queue import Queue
from worker.redis_server import RedisServer

MiB = 1024 * 1024
# What a preview build holds at most: the 1024 x 1024 Downscaler (24 B of sums + 4 B of coverage
# a pixel: 28 MiB), one HMGET batch of tile pixels (READ_BYTES) and redis-py's copy of it as it
# parses the reply (another READ_BYTES), a 64-row band being converted to 8 bits (~5 MiB), and
# the tile grid: 28 + 16 + 5 = 49 MiB, rounded up. The old code held the whole image: 805 MB of
# tile pixels, then an 805 MB float32 canvas, then its 8-bit conversion.
PEAK_BUDGET = 64 * MiB
assert 2 * READ_BYTES <= 16 * MiB


def colour(tile: int) -> tuple[float, float, float]:
    """Each tile's constant colour: multiples of 1/64, so block sums and means are exact."""
    return (tile % 64) / 64, (tile // 64 % 64) / 64, (tile * 7 % 65) / 64


def commit_tiles(queue: Queue, job: str, tiles: set[int]) -> None:
    """Take every tile of the job and commit those in `tiles` with their constant colour."""
    while (tile := queue.take_new("filler", [job])) is not None:
        if tile.tile in tiles:
            r = tile.rect
            pixels = np.empty((r[3] - r[1], r[2] - r[0], 3), np.float32)
            pixels[:] = colour(tile.tile)
            assert queue.commit(tile, "filler", encode_pixels(pixels, r), 1, 0.0) == "committed"


def png_pixels(data: bytes) -> np.ndarray:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "preview.png"
        path.write_bytes(data)
        return read_image(path)[0]


@pytest.fixture(scope="module")
def plain_redis(tmp_path_factory):
    with RedisServer(tmp_path_factory.mktemp("redis-previews"), appendonly=False) as server:
        yield server


@pytest.fixture(scope="module")
def big_job(plain_redis):
    """An 8192 x 8192 job of 256 x 256 tiles, every tile committed."""
    queue = Queue.from_url(plain_redis.url)
    job = queue.create_job("0" * 64, 8192, 8192, 256)
    commit_tiles(queue, job, set(range(32 * 32)))
    yield queue, job
    queue.r.flushall()
    queue.r.close()


@pytest.mark.slow
def test_preview_of_an_8192_job_is_1024_wide_exact_and_bounded_in_memory(
    big_job, plain_redis, tmp_path
):
    queue, job = big_job
    rec = queue.job(job)
    assert rec["tiles_done"] == 1024
    tracemalloc.start()
    try:
        png = build_preview(queue, rec)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < PEAK_BUDGET, f"{peak / MiB:.1f} MiB"
    got = png_pixels(png)
    assert got.shape == (1024, 1024, 3)
    # each 256-pixel tile is a 32 x 32 block of the preview, its constant colour exactly
    want = np.array([colour(t) for t in range(1024)], np.float32).reshape(32, 32, 3)
    want = np.repeat(np.repeat(want, 32, axis=0), 32, axis=1)
    assert np.array_equal(got, linear_to_srgb8(want))

    settings = Settings(redis_url=plain_redis.url, data_dir=tmp_path, assembler=False)
    server = ApiServer(settings).start()
    try:
        r = httpx.get(
            f"{server.url}/api/v1/jobs/{job}/preview.png", headers=server.headers, timeout=120
        )
        assert r.status_code == 200 and r.headers["content-type"] == "image/png"
        assert np.array_equal(png_pixels(r.content), got)
    finally:
        server.stop()


def reference_preview(width, height, tile_size, done: set[int], f: int) -> np.ndarray:
    """The expected preview, the slow way: the full image (rendered tiles in their colour,
    elsewhere the preview-sized checkerboard's pixel under it), summed per f x f block."""
    pw, ph = -(-width // f), -(-height // f)
    checker = checkerboard(pw, ph)
    img = np.repeat(np.repeat(checker, f, axis=0), f, axis=1)[:height, :width].astype(np.float64)
    for t, r in enumerate(tile_grid(width, height, tile_size)):
        if t in done:
            img[r.y0 : r.y1, r.x0 : r.x1] = np.float32(colour(t))
    starts_y, starts_x = np.arange(0, height, f), np.arange(0, width, f)
    sums = np.add.reduceat(np.add.reduceat(img, starts_y, axis=0), starts_x, axis=1)
    area = np.outer(np.diff(starts_y, append=height), np.diff(starts_x, append=width))
    return (sums / area[:, :, None]).astype(np.float32)


# What the assembler holds while it writes a big job (the same finding: the API's memory): one
# row of tiles at a time. For 256 x 256 tiles of an 8192-wide image, one HMGET of a row's 32 tiles
# (24 MiB) and redis-py's copy of it as it parses (24 MiB), the band they are pasted into
# (24 MiB), and a 64-row slice being converted to 8-bit sRGB (tracer.imageio.CONVERT_ROWS: its
# clipped float32 copy, index arrays and codes, about 17 bytes a channel value: 27 MiB): about
# 100 MiB, rounded up. The old assembler held every tile's pixels (805 MB), the stitched image
# (805 MB) and its whole 8-bit conversion.
ASSEMBLY_BUDGET = 128 * MiB


@pytest.mark.slow
def test_the_assembler_writes_an_8192_job_a_row_of_tiles_at_a_time(big_job, tmp_path):
    """The 8192 x 8192 job's EXR and PNG, written band by band: every tile's colour is exact in
    both files, and the peak of what Python holds stays within ASSEMBLY_BUDGET (measured: 99
    MiB; the whole-image assembler before it: 1,563 MiB). It runs before the next test, which
    flushes Redis."""
    from service.assembler import Assembler
    from service.imaging import image_path

    queue, job = big_job
    tracemalloc.start()
    try:
        assert Assembler(queue, tmp_path).assemble(job) == "done"
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < ASSEMBLY_BUDGET, f"{peak / MiB:.0f} MiB"
    exr, meta = read_image(image_path(tmp_path, job, "exr"))
    png, _ = read_image(image_path(tmp_path, job, "png"))
    assert exr.shape == png.shape == (8192, 8192, 3) and meta["rayfarm:job"] == job
    for t, r in enumerate(tile_grid(8192, 8192, 256)):
        want = np.asarray(colour(t), np.float32)
        assert (exr[r.y0 : r.y1, r.x0 : r.x1] == want).all(), t
        assert (png[r.y0 : r.y1, r.x0 : r.x1] == linear_to_srgb8(want)).all(), t


def test_preview_of_a_partly_rendered_big_job_averages_blocks_across_tiles(plain_redis):
    """2100 x 1000 in 100-pixel tiles: shrunk by 3 (700 x 334), blocks straddle tiles; a third
    of the tiles not rendered: there the checkerboard, at the preview's size."""
    queue = Queue.from_url(plain_redis.url)
    try:
        job = queue.create_job("1" * 64, 2100, 1000, 100)
        done = {t for t in range(210) if t % 3}
        commit_tiles(queue, job, done)
        got = png_pixels(build_preview(queue, queue.job(job)))
        assert got.shape == (334, 700, 3)
        want = reference_preview(2100, 1000, 100, done, 3)
        assert np.array_equal(got, linear_to_srgb8(want))
        # a block wholly in an unrendered tile is today's checkerboard, at the new size
        y, x = 0, 0  # tile 0 is not rendered: preview pixels 0..32
        assert np.array_equal(got[y : y + 33, x : x + 33],
                              linear_to_srgb8(checkerboard(700, 334)[:33, :33]))  # fmt: skip
        assert queue.job(job)["tiles_done"] == len(done)
    finally:
        queue.r.flushall()
        queue.r.close()


def test_preview_of_a_small_job_is_the_image_on_a_checkerboard_as_before():
    """Up to 1024 pixels the preview is full size: the tiles pasted on the checkerboard."""
    width, height, size = 100, 70, 16
    rects = tile_grid(width, height, size)
    rng = np.random.default_rng(12)
    pixels = {t: encode_pixels(rng.random((r.height, r.width, 3), np.float32), r)
              for t, r in enumerate(rects) if t % 4}  # fmt: skip
    want = stitch(width, height, size, pixels, checkerboard(width, height))
    assert np.array_equal(png_pixels(preview_png(width, height, size, pixels)),
                          linear_to_srgb8(want))  # fmt: skip
