"""The farm under faults: no tile lost, none doubled, and the image is the local render's, bit
for bit. Real Redis (the session's private server), real worker processes (`python -m
service.cli worker`), real crashes (SIGKILL, RAYFARM_FAULT=crash:<tile>), real stalls (SIGSTOP),
a real Redis crash (SIGKILL, restart on the same AOF).

Workers run with a 1.5 s lease and a 0.3 s heartbeat so that reclaiming is quick.
"""

from __future__ import annotations

import os
import re
import signal
import time

import numpy as np
import pytest
from farm_harness import (
    LEASE_MS,
    Reconciler,
    Workers,
    all_events,
    assert_exactly_once,
    assert_identical,
    describe,
    event_key,
    finish,
    pending,
    pending_tiles,
    redis_back,
    reference,
    stitch,
    submit,
    tile_events,
    wait_all_committed,
    wait_for,
    with_spp,
)

from scenes import feature_scene
from tracer.tiles import tile_grid
from worker.queue import Queue, Tile, k_tiles

# 96x72: 30 tiles of 16 px, 2 of 64. LIGHT renders in ~0.1 s in all; HEAVY in ~2 s with the
# native hits stage, its tiles taking 20-470 ms each: long enough to catch a worker in the middle
# of one (spp 128 was that with the numpy walk; the kernel renders it in 0.5 s, tiles 4-120 ms).
LIGHT = with_spp(feature_scene(96, 72), 4)
HEAVY = with_spp(feature_scene(96, 72), 384)
SMALL = with_spp(feature_scene(48, 36), 8)  # 9 tiles of 16 px

JOB_TIMEOUT = 45.0


def committed(queue: Queue, job: str) -> set[int]:
    return queue.committed_tiles(job)


def worker_of(queue: Queue, job: str) -> dict[int, str]:
    """tile → the worker whose result was committed (from the tile events)."""
    return {int(f["tile"]): f["worker"] for _, f in tile_events(queue, job)}


def holding(queue: Queue, farm: Workers, job: str):
    """(worker process, tile) for a running worker of ours that holds an uncommitted tile."""
    done = committed(queue, job)
    for consumer, tile in pending_tiles(queue, job).items():
        proc = farm.by_consumer(consumer)
        if proc is not None and proc.running and tile not in done:
            return proc, tile
    return None


# -- 1 ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("n_workers", [1, 2, 4])
def test_farm_image_is_bit_identical(redis_server, queue, tmp_path, n_workers):
    """Tile sizes 16 and 64 (two jobs at once) through 1, 2 and 4 workers: the stitched images
    equal the local render bit for bit, and every tile was committed exactly once."""
    with Workers(redis_server.url, tmp_path, n=n_workers) as farm:
        jobs = {size: submit(queue, LIGHT, size, name=f"t{size}") for size in (16, 64)}

        def diag():
            return describe(queue, *jobs.values(), workers=farm)

        for job in jobs.values():
            wait_all_committed(queue, job, JOB_TIMEOUT, diag)
        assert_exactly_once(queue, jobs.values(), diag=diag)
        for size, job in jobs.items():
            assert queue.job(job)["tiles_total"] == len(tile_grid(96, 72, size))
            assert_identical(finish(queue, job), reference(LIGHT, size), f"tile size {size}")
            assert queue.job(job)["status"] == "done"
        assert queue.queue_depth() == 0
        assert all(p.running for p in farm.procs), diag()


# -- 2 ------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_kill9_mid_tile_repeatedly(redis_server, queue, tmp_path):
    """SIGKILL a worker in the middle of a tile three times during one job, starting a
    replacement each time: each orphaned tile is reclaimed past its lease and rendered by another
    worker; nothing is lost, nothing committed twice, the image is bit-identical."""
    with Reconciler(queue), Workers(redis_server.url, tmp_path, n=2) as farm:
        farm.wait_ready(queue)
        job = submit(queue, HEAVY, 16)

        def diag():
            return describe(queue, job, workers=farm)

        kills: list[tuple[str, int]] = []
        while len(kills) < 3:
            proc, tile = wait_for(lambda: holding(queue, farm, job), 30, "a busy worker", diag)
            assert proc.kill9() == -signal.SIGKILL
            if tile in committed(queue, job):  # it committed a moment before the kill
                farm.start(1)
                continue
            kills.append((proc.consumer, tile))
            farm.start(1)

        wait_all_committed(queue, job, JOB_TIMEOUT, diag)
        assert_exactly_once(queue, [job], diag=diag)
        by = worker_of(queue, job)
        for consumer, tile in kills:
            assert by[tile] != consumer, f"tile {tile} committed by its killed worker\n{diag()}"
        assert not pending(queue, job) and queue.r.xlen(k_tiles(job)) == 0, diag()
        assert_identical(finish(queue, job), reference(HEAVY, 16))


# -- 3 ------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_stalled_worker_late_result_is_discarded(redis_server, queue, tmp_path):
    """SIGSTOP a worker holding a tile; past the lease another worker takes the tile and commits
    it. After SIGCONT the stalled worker finishes its render, and its commit is refused (lost or
    duplicate): one commit per tile, the image unchanged and bit-identical, and the worker's own
    count holds only the tiles it committed."""
    with Reconciler(queue), Workers(redis_server.url, tmp_path, n=2) as farm:
        farm.wait_ready(queue)
        job = submit(queue, HEAVY, 16)

        def diag():
            return describe(queue, job, workers=farm)

        while True:
            proc, tile = wait_for(lambda: holding(queue, farm, job), 30, "a busy worker", diag)
            proc.signal(signal.SIGSTOP)
            stopped = time.monotonic()
            time.sleep(0.1)
            if tile not in committed(queue, job):
                break
            proc.signal(signal.SIGCONT)  # it committed just before the stop: pick another

        wait_for(lambda: tile in committed(queue, job), JOB_TIMEOUT, f"tile {tile} retaken", diag)
        assert time.monotonic() - stopped >= LEASE_MS / 1000, "retaken before the lease ran out"
        assert worker_of(queue, job)[tile] != proc.consumer, diag()
        wait_all_committed(queue, job, JOB_TIMEOUT, diag)
        before = stitch(queue, job)
        stats_before = queue.stats()["tiles_done"]

        # SIGTERM right after SIGCONT: the worker finishes the stalled tile, sends its result and
        # exits, so once it has exited its late result has been settled, however it was
        proc.signal(signal.SIGCONT)
        proc.signal(signal.SIGTERM)
        assert proc.popen.wait(20) == 0, diag()

        (info,) = [w for w in queue.workers() if w["id"] == proc.consumer]  # its final counts
        mine = sum(1 for w in worker_of(queue, job).values() if w == proc.consumer)
        assert int(info["tiles_done"]) == mine, f"{info}: committed {mine}\n{diag()}"
        assert queue.stats()["tiles_done"] == stats_before
        assert_exactly_once(queue, [job], diag=diag)
        after = stitch(queue, job)
        assert_identical(after, before, "image after the late result")
        assert_identical(finish(queue, job), reference(HEAVY, 16))


# -- 4 ------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_redis_crash_mid_job(redis_server, queue, tmp_path):
    """SIGKILL Redis in the middle of a job, restart it on the same AOF: the workers reconnect,
    the reconciler re-queues whatever the crash lost, the job completes exactly once."""
    with (
        redis_back(redis_server),
        Reconciler(queue) as rec,
        Workers(redis_server.url, tmp_path, n=2) as farm,
    ):
        farm.wait_ready(queue)
        job = submit(queue, HEAVY, 16)

        def diag():
            return describe(queue, job, workers=farm) + f"\nreconciler {vars(rec)}"

        wait_for(lambda: len(committed(queue, job)) >= 6, JOB_TIMEOUT, "6 tiles", diag)
        redis_server.kill()
        time.sleep(1.0)  # the workers' renders finish against a dead Redis
        redis_server.restart()
        at_restart = len(committed(queue, job))
        assert at_restart < 30, "the job finished before Redis was killed; use a heavier scene"

        wait_all_committed(queue, job, JOB_TIMEOUT, diag)
        assert all(p.running for p in farm.procs), f"a worker died with Redis\n{diag()}"
        alive = {w["id"] for w in queue.workers() if w["alive"]}
        assert {p.consumer for p in farm.procs} <= alive, diag()
        assert_exactly_once(queue, [job], diag=diag)
        assert_identical(finish(queue, job), reference(HEAVY, 16))


@pytest.mark.slow
def test_a_worker_outlives_redis_going_silent(redis_server, queue, tmp_path):
    """Redis stops answering mid-job (SIGSTOP: to a worker that is what a cut link looks like,
    its commands time out after max(5 s, 2 leases)): the worker logs it and keeps retrying, and
    when Redis answers again the job completes exactly once, bit-identical. (A worker whose
    commit timed out used to exit: only ConnectionError was caught; seen in the multi-host
    link-cut test once tiles got fast enough for the cut to land during a commit.)"""
    with Reconciler(queue), Workers(redis_server.url, tmp_path, n=1) as farm:
        farm.wait_ready(queue)
        job = submit(queue, HEAVY, 16)

        def diag():
            return describe(queue, job, workers=farm)

        wait_for(lambda: len(committed(queue, job)) >= 3, JOB_TIMEOUT, "3 tiles", diag)
        (proc,) = farm.procs
        os.kill(redis_server.pid, signal.SIGSTOP)
        try:  # silent until the worker has seen a command time out (its 5 s socket timeout)
            wait_for(lambda: "Redis unreachable; retrying" in proc.log(), 60,
                     "the worker to see Redis time out", diag)  # fmt: skip
        finally:
            os.kill(redis_server.pid, signal.SIGCONT)
        assert len(committed(queue, job)) < 30, "the job finished before Redis went silent"
        wait_all_committed(queue, job, JOB_TIMEOUT, diag)
        assert proc.running, f"the worker died while Redis was silent\n{diag()}"
        assert "Redis unreachable; retrying" in proc.log(), proc.log()[-2000:]
        assert "TimeoutError" in proc.log()
        assert_exactly_once(queue, [job], diag=diag)
        assert_identical(finish(queue, job), reference(HEAVY, 16))


# -- 5 ------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_poison_tile_is_dead_lettered(redis_server, queue, tmp_path):
    """A tile that crashes every worker that takes it (os._exit(70)) is delivered
    --max-deliveries (2) times, then dead-lettered: its job fails naming the tile; a job queued
    alongside, which has no such tile, completes normally."""
    crash = 20
    with (
        Reconciler(queue),
        Workers(redis_server.url, tmp_path, env={"RAYFARM_FAULT": f"crash:{crash}"},
                args=["--max-deliveries", "2"]) as farm,
    ):  # fmt: skip
        farm.start(2)
        farm.wait_ready(queue)
        bad = submit(queue, LIGHT, 16)  # 30 tiles: has tile 20
        good = submit(queue, SMALL, 16)  # 9 tiles: has none
        assert crash < queue.job(bad)["tiles_total"] and crash >= queue.job(good)["tiles_total"]

        def diag():
            return describe(queue, bad, good, workers=farm) + f"\ncrashes {crashes}"

        crashes: list[tuple[str, int]] = []
        seen: set[int] = set()

        def reap():
            for p in list(farm.procs):  # restart crashed workers, as a supervisor would
                if p.pid not in seen and not p.running:
                    seen.add(p.pid)
                    crashes.append((p.consumer, p.returncode))
                    farm.start(1)

        def settled():
            reap()
            rec = queue.job(bad)
            return rec["status"] == "failed" and len(committed(queue, good)) == 9

        wait_for(settled, JOB_TIMEOUT, "the poison job to fail and the other to complete", diag)

        assert [rc for _, rc in crashes] == [70, 70], f"want exactly 2 crashes\n{diag()}"
        rec = queue.job(bad)
        rect = tuple(tile_grid(96, 72, 16)[crash])
        assert re.search(rf"\btile {crash}\b", rec["error"]), rec
        assert str(rect) in rec["error"], rec
        assert rec["finished_at"] is not None
        letters = [d for d in queue.dead_letters() if d["job"] == bad]
        assert len(letters) == 1, diag()
        assert letters[0]["tile"] == str(crash) and letters[0]["deliveries"] == "3", letters
        assert queue.dead_letters()[0]["job"] == bad and len(queue.dead_letters()) == 1
        assert queue.stats()["dead_letters"] == 1
        assert crash not in committed(queue, bad)
        assert bad not in queue.active_jobs() and not queue.r.exists(k_tiles(bad)), diag()
        status_events = [f["status"] for _, f in all_events(queue, bad) if f["type"] == "status"]
        assert status_events[-1] == "failed", status_events

        wait_all_committed(queue, good, JOB_TIMEOUT, diag)
        assert_exactly_once(queue, [good], farm_total=False, diag=diag)
        bad_done = queue.job(bad)["tiles_done"]
        assert bad_done == len(committed(queue, bad))
        assert queue.stats()["tiles_done"] == 9 + bad_done, diag()
        assert_identical(finish(queue, good), reference(SMALL, 16))
        assert queue.job(good)["status"] == "done"
        time.sleep(0.5)  # the farm carries on: no further crash once the bad job is gone
        reap()
        assert len(crashes) == 2 and len(farm.running()) == 2, diag()


# -- 6 ------------------------------------------------------------------------------------------
def test_cancel_mid_job(redis_server, queue, tmp_path):
    """Cancel a job while workers are rendering it: it is cancelled, its stream is gone, the
    results still in flight are discarded as stale, no pixel appears after the cancel, and the
    workers go on with the other job."""
    with Reconciler(queue), Workers(redis_server.url, tmp_path, n=2) as farm:
        farm.wait_ready(queue)
        a = submit(queue, HEAVY, 16, priority=1)  # taken first
        b = submit(queue, SMALL, 16)

        def diag():
            return describe(queue, a, b, workers=farm)

        def in_flight():
            """(worker, tile, entry, fields) of a tile held right now; None to look again (the
            worker may commit between the two reads)."""
            if len(committed(queue, a)) < 4 or (held := holding(queue, farm, a)) is None:
                return None
            proc, tile = held
            mine = [p["message_id"] for p in pending(queue, a) if p["consumer"] == proc.consumer]
            found = queue.r.xrange(k_tiles(a), mine[0], mine[0]) if mine else []
            if not found or Tile.from_entry(mine[0], found[0][1]).tile != tile:  # it moved on
                return None
            return proc, tile, mine[0], found[0][1]

        proc, tile, entry, fields = wait_for(
            in_flight, JOB_TIMEOUT, "job a half way, a tile in flight", diag
        )
        assert queue.cancel(a) == "cancelled"
        done_at_cancel = committed(queue, a)
        pixels_at_cancel = queue.tile_pixels(a)

        rec = queue.job(a)
        assert rec["status"] == "cancelled" and rec["finished_at"] is not None, rec
        assert not queue.r.exists(k_tiles(a)), "the cancelled job's stream is still there"
        assert a not in queue.active_jobs()
        assert queue.queue_depth() == queue.r.xlen(k_tiles(b))
        assert queue.cancel(a) == "cancelled"  # idempotent

        # A late result for the cancelled job, exactly as the worker holding it will send it:
        late = Tile.from_entry(entry, fields)
        assert late.tile == tile
        zeros = np.zeros((late.y1 - late.y0, late.x1 - late.x0, 3), "<f4").tobytes()
        assert queue.commit(late, proc.consumer, zeros, 1, 0.1) == "stale"
        wait_all_committed(queue, b, JOB_TIMEOUT, diag)
        assert_exactly_once(queue, [b], farm_total=False, diag=diag)
        assert_identical(finish(queue, b), reference(SMALL, 16))
        assert queue.queue_depth() == 0
        assert len(farm.running()) == 2, diag()
        # ...and the worker's own, whenever it comes: SIGTERM makes each worker finish the tile
        # it holds, send the result and exit, so after the exits every late result is settled
        farm.stop_all()
        assert [p.returncode for p in farm.procs] == [0, 0], diag()

        assert committed(queue, a) == done_at_cancel, "tiles were committed after the cancel"
        assert queue.tile_pixels(a) == pixels_at_cancel, "pixels changed after the cancel"
        rec = queue.job(a)
        assert rec["status"] == "cancelled" and rec["tiles_done"] == len(done_at_cancel), rec
        assert queue.stats()["tiles_done"] == len(done_at_cancel) + 9
        events = all_events(queue, a)
        cut = next(i for i, (_, f) in enumerate(events) if f.get("status") == "cancelled")
        assert all(f["type"] != "tile" for _, f in events[cut:]), events[cut:]


# -- 7 ------------------------------------------------------------------------------------------
def test_priority_job_first(redis_server, queue, tmp_path):
    """Two queued jobs, the later with a higher priority; one worker renders every tile of the
    high-priority job before the first tile of the other."""
    low = submit(queue, with_spp(LIGHT, 8), 16, priority=0)
    time.sleep(0.01)
    high = submit(queue, LIGHT, 16, priority=5)
    assert queue.active_jobs() == [high, low]
    with Workers(redis_server.url, tmp_path, n=1) as farm:

        def diag():
            return describe(queue, high, low, workers=farm)

        wait_all_committed(queue, high, JOB_TIMEOUT, diag)
        wait_all_committed(queue, low, JOB_TIMEOUT, diag)
        assert_exactly_once(queue, [high, low], diag=diag)
        last_high = max(event_key(i) for i, _ in tile_events(queue, high))
        first_low = min(event_key(i) for i, _ in tile_events(queue, low))
        assert last_high[0] < first_low[0], (last_high, first_low, diag())
        assert_identical(finish(queue, high), reference(LIGHT, 16))
        assert_identical(finish(queue, low), reference(with_spp(LIGHT, 8), 16))


# -- 8 ------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_sigterm_finishes_current_tile(redis_server, queue, tmp_path):
    """SIGTERM in the middle of a tile: the worker commits that tile, takes no other, exits 0,
    and says it is gone at once (its alive key is deleted, not left to expire)."""
    with Workers(redis_server.url, tmp_path, n=1) as farm:
        farm.wait_ready(queue)
        proc = farm.procs[0]
        job = submit(queue, HEAVY, 48)  # 4 tiles of 200-870 ms

        def diag():
            return describe(queue, job, workers=farm)

        _, tile = wait_for(lambda: holding(queue, farm, job), 30, "a tile in flight", diag)
        before = committed(queue, job)
        proc.signal(signal.SIGTERM)
        rc = proc.popen.wait(20)
        me = next(w for w in queue.workers() if w["id"] == proc.consumer)  # at once
        assert rc == 0, diag()
        assert not me["alive"], f"alive key still there after a clean exit: {me}"
        assert me["current"] == "", me
        assert committed(queue, job) == before | {tile}, diag()
        assert worker_of(queue, job)[tile] == proc.consumer
        assert not [p for p in pending(queue, job) if p["consumer"] == proc.consumer], diag()
        x0, y0, x1, y1 = tile_grid(96, 72, 48)[tile]
        got = np.frombuffer(queue.tile_pixels(job)[tile], "<f4").reshape(y1 - y0, x1 - x0, 3)
        assert_identical(got, reference(HEAVY, 48)[y0:y1, x0:x1], f"tile {tile}")
        assert "stopped after" in proc.log()


# -- 9 ------------------------------------------------------------------------------------------
def test_reconciler_restores_a_lost_tile_stream(redis_server, queue, tmp_path):
    """Data loss: a live job's tiles stream is gone (evicted, lost in a partial restore). The
    reconciler re-queues every uncommitted tile, and the stream it recreates must have the
    "workers" consumer group, or XREADGROUP fails (NOGROUP), take_new skips the job, and the job
    never completes."""
    job = submit(queue, LIGHT, 16)
    queue.r.delete(k_tiles(job))
    assert queue.reconcile(job) == 30
    groups = [g["name"].decode() for g in queue.r.xinfo_groups(k_tiles(job))]
    assert groups == ["workers"], (
        f"reconcile recreated {k_tiles(job)} without the 'workers' consumer group "
        f"(groups: {groups}): no worker can take the 30 re-queued tiles"
    )
    with Reconciler(queue), Workers(redis_server.url, tmp_path, n=1) as farm:

        def diag():
            return describe(queue, job, workers=farm)

        wait_all_committed(queue, job, 15, diag)
        assert_exactly_once(queue, [job], diag=diag)
        assert_identical(finish(queue, job), reference(LIGHT, 16))


def test_the_last_commit_and_a_submit_wake_their_waiters(queue):
    """The assembler blocks on rf:assemble:wake and idle workers on rf:events instead of
    polling: the job's last commit pushes it there (one push, not one per tile), wait_assemble
    takes the push and clears the list, and a submit is a farm event after the id a worker
    last saw. No worker process: tiles are taken and committed here, as a worker would."""
    seen = queue.last_event_id()
    job = submit(queue, SMALL, 16)
    assert queue.wait_farm_event(seen, 0.05) != seen  # the submit's "queued" event
    assert queue.wait_assemble(0.01) is False  # nothing complete yet
    n = len(tile_grid(48, 36, 16))
    for k in range(n):
        tile = queue.take_new("w1", [job])
        assert tile is not None
        h, w = tile.y1 - tile.y0, tile.x1 - tile.x0
        assert queue.commit(tile, "w1", bytes(12 * h * w), 0, 0.0) == "committed"
        assert queue.r.llen("rf:assemble:wake") == (1 if k == n - 1 else 0)
    assert queue.to_assemble() == [job]
    assert queue.wait_assemble(0.01) is True
    assert queue.r.llen("rf:assemble:wake") == 0
    assert queue.reconcile(job) == 0  # already in rf:assemble: no second push
    assert queue.r.llen("rf:assemble:wake") == 0
