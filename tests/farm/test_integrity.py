"""Issue 12, findings 1 and 2: a job never finishes with tiles missing, the reconciler's passes
are bounded on a huge job, and cancel reaches a tile that is being rendered.

Real Redis (the session's private server), real worker processes, the real assembler."""

from __future__ import annotations

import pytest
from farm_harness import (
    Workers,
    assert_exactly_once,
    assert_identical,
    describe,
    reference,
    stitch,
    submit,
    wait_all_committed,
    wait_for,
    with_spp,
)

from scenes import feature_scene
from service.assembler import Assembler
from tracer.loading import load_scene
from tracer.render import RenderStopped, render_tile
from tracer.world import World
from worker.queue import RECONCILE_BATCH, k_pixels, k_tiles, k_worker

LIGHT = with_spp(feature_scene(96, 72), 4)  # 30 tiles of 16 px
SMALL = with_spp(feature_scene(48, 36), 8)  # 9 tiles of 16 px
# one 32x32 tile at 65536 spp: about a minute on one core, rendered one pixel per batch
EXPENSIVE = with_spp(feature_scene(32, 32), 65536)


def test_assembler_rerenders_tiles_whose_pixels_are_gone(redis_server, queue, tmp_path):
    """Every tile committed, then two tiles' pixels deleted (as `DELETE /jobs/<id>:pixels`
    could do before ids were validated): the assembler must not mark the job done with black
    tiles; it un-commits them, a worker renders them again, and the image is the local one."""
    assembler = Assembler(queue, tmp_path / "data")
    with Workers(redis_server.url, tmp_path, n=1) as farm:

        def diag():
            return describe(queue, job, workers=farm)

        job = submit(queue, LIGHT, 16)
        wait_all_committed(queue, job, 30, diag)
        assert queue.r.hdel(k_pixels(job), 3, 17) == 2
        assert assembler.assemble(job) == "incomplete", diag()
        rec = queue.job(job)
        assert rec["status"] in ("queued", "rendering"), rec
        assert job not in queue.to_assemble()
        wait_for(lambda: queue.r.hlen(k_pixels(job)) == 30, 30, "tiles 3 and 17 again", diag)
        wait_all_committed(queue, job, 30, diag)
        assert assembler.assemble(job) == "done", diag()
    assert queue.job(job)["tiles_done"] == 30
    assert_identical(stitch(queue, job), reference(LIGHT, 16))
    assert (tmp_path / "data").exists()


def test_reconcile_is_bounded_on_a_huge_job(queue):
    """A 200,000-tile job (1-px tiles, nothing rendered) with four tiles lost from its stream:
    no reconcile call looks at more than RECONCILE_BATCH tiles (the script counts what it
    examined), and over several calls exactly the four lost tiles are queued again, once."""
    width, height, total = 500, 400, 200_000
    scene = "0" * 64
    queue.put_scene(scene, "{}", {})
    job = queue.create_job(scene, width, height, 1)
    assert queue.r.xlen(k_tiles(job)) == total
    lost = {5, 6, total - 2, total - 1}  # tile t is the stream's (t+1)-th entry
    head = queue.r.xrange(k_tiles(job), "-", "+", count=7)[5:]
    tail = queue.r.xrevrange(k_tiles(job), "+", "-", count=2)
    assert {int(f[b"tile"]) for _, f in head + tail} == lost
    entries = [e for e, _ in head + tail]
    assert queue.r.xdel(k_tiles(job), *entries) == 4
    calls, requeued = 0, 0
    while True:
        added, examined = queue.reconcile_step(job)
        calls += 1
        assert examined <= RECONCILE_BATCH, f"call {calls} examined {examined} tiles"
        requeued += added
        if not queue.r.exists(f"rf:job:{job}:scan"):
            break
        assert calls < 1000
    assert calls >= 2 * total // RECONCILE_BATCH  # the stream, then the tile indices
    assert requeued == 4
    assert queue.r.xlen(k_tiles(job)) == total
    tail = queue.r.xrevrange(k_tiles(job), "+", "-", count=4)
    assert {int(f[b"tile"]) for _, f in tail} == lost
    assert queue.reconcile_step(job) == (0, 0)  # nothing missing: O(1)
    assert not queue.r.exists(f"rf:job:{job}:seen")


def test_cancel_aborts_the_tile_being_rendered(redis_server, queue, tmp_path):
    """A job of one very expensive tile is cancelled while a worker renders it: the worker drops
    the tile (says so, commits nothing, counts nothing) and goes on to the next job."""
    with Workers(redis_server.url, tmp_path, n=1) as farm:
        farm.wait_ready(queue)
        (proc,) = farm.procs
        job = submit(queue, EXPENSIVE, 32)

        def diag():
            return describe(queue, job, workers=farm)

        def current():
            return queue.r.hget(k_worker(proc.consumer), "current") or b""

        wait_for(lambda: current() == f"{job}:0".encode(), 30, "the worker on the tile", diag)
        assert queue.cancel(job) == "cancelled"
        wait_for(lambda: "tile aborted" in proc.log(), 10, "the worker to abort the tile", diag)
        wait_for(lambda: current() == b"", 10, "the worker's current tile cleared", diag)
        info = queue.r.hgetall(k_worker(proc.consumer))
        assert info[b"tiles_done"] == b"0" and info[b"tiles_aborted"] == b"1", info
        assert queue.r.hlen(k_pixels(job)) == 0
        assert queue.job(job)["tiles_done"] == 0
        assert queue.stats().get("tiles_done", 0) == 0

        nxt = submit(queue, SMALL, 16)
        wait_all_committed(queue, nxt, 30, lambda: describe(queue, nxt, workers=farm))
        assert_exactly_once(queue, [nxt], diag=diag)
        assert_identical(stitch(queue, nxt), reference(SMALL, 16))
        assert proc.running


ADAPTIVE = feature_scene(24, 16)
ADAPTIVE["image"]["adaptive"] = {"min_spp": 4, "max_spp": 64, "threshold": 0.01}


@pytest.mark.parametrize("doc", [with_spp(feature_scene(24, 16), 64), ADAPTIVE],
                         ids=["plain", "adaptive"])  # fmt: skip
def test_should_stop_changes_nothing_until_it_fires(doc):
    """render_tile's should_stop: asked between batches (64 spp: 256 pixels a batch), never
    changing a pixel while it says no (plain and adaptive sampling), and raising RenderStopped
    once it says yes."""
    world = World(load_scene(doc))
    asked = []
    got = render_tile(world, (0, 0, 24, 16), None, lambda: asked.append(1) and False)
    assert len(asked) >= 2
    assert_identical(got, render_tile(world, (0, 0, 24, 16)), "with should_stop")
    calls = []
    with pytest.raises(RenderStopped):
        render_tile(world, (0, 0, 24, 16), None, lambda: calls.append(1) or len(calls) > 1)
    assert len(calls) == 2
