"""The per-job blocklist (issue 14): a tile whose render raises on a worker is tried again on
another, and a worker on whom BLOCK_AFTER of a job's tiles raised is kept off that job (as
Flamenco does); the job fails only when a tile has been delivered max_deliveries times or no
live worker is left that may take it. A scene that does not build still fails its job at once
(tests/farm/test_worker_errors.py). Real worker processes; the faulty one raises on every tile
(RAYFARM_FAULT=raise:*)."""

from __future__ import annotations

from farm_harness import (
    Workers,
    assert_identical,
    finish,
    reference,
    submit,
    wait_all_committed,
    wait_for,
)

from scenes import feature_scene
from worker.controls import JobControls
from worker.queue import BLOCK_AFTER, Queue, k_errors


def test_a_faulty_worker_is_kept_off_the_job_and_a_healthy_one_finishes_it(
    redis_server, queue: Queue, tmp_path
):
    doc = feature_scene(128, 96)
    doc["image"]["spp"] = 512
    job = submit(queue, doc, 8)  # 192 tiles: about 4 s of work for the healthy worker
    with Workers(redis_server.url, tmp_path / "w") as workers:
        workers.start(1, args=["--name", "healthy"])
        wait_for(lambda: "healthy" in {w["id"] for w in queue.workers() if w["alive"]}, 30,
                 "the healthy worker", workers.describe)  # fmt: skip
        workers.start(1, env={"RAYFARM_FAULT": "raise:*"}, args=["--name", "faulty"])
        wait_for(lambda: queue.blocked_workers(job) == ["faulty"], 30,
                 "the faulty worker blocked", workers.describe)  # fmt: skip
        assert queue.job(job)["status"] in ("queued", "rendering")  # the job lives on
        wait_all_committed(queue, job, 90, workers.describe)
    assert_identical(finish(queue, job), reference(doc, 8))
    failed_here = {int(t) for t, v in queue.r.hgetall(k_errors(job)).items()
                   if v.decode().startswith("faulty\t")}  # fmt: skip
    assert len(failed_here) == BLOCK_AFTER  # then it took no more of the job's tiles
    detail = JobControls(queue).tile_detail(queue.job(job))
    retried = [t for t in detail if t["tile"] in failed_here]
    assert all(t["state"] == "done" and t["worker"] == "healthy" for t in retried)
    assert all(t["error"].endswith(f"injected fault on tile {t['tile']}") for t in retried)


def test_a_job_fails_when_no_live_worker_may_take_its_tiles(redis_server, queue, tmp_path):
    job = submit(queue, feature_scene(48, 36), 8)
    with Workers(redis_server.url, tmp_path / "w") as workers:
        workers.start(1, env={"RAYFARM_FAULT": "raise:*"}, args=["--name", "alone"])
        wait_for(lambda: queue.job(job)["status"] == "failed", 30, "the job failed",
                 workers.describe)  # fmt: skip
    rec = queue.job(job)
    assert rec["error"].startswith("every live worker failed tiles of this job; the last: ")
    assert "injected fault on tile" in rec["error"]
    assert queue.blocked_workers(job) == ["alone"]
