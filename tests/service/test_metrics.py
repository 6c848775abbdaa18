"""GET /metrics as an operator graphs it (issue 14, item 6): jobs submitted and finished (done,
failed, cancelled), done jobs' seconds, tiles by state, and the process's own metrics; the farm's
numbers come from Redis, so two API processes report the same and a restarted one goes on
counting where the last stopped. A real API, a real worker, the real Redis."""

from __future__ import annotations

import pytest
from api_client import TILE, metric_values, submit, wait_status
from farm_harness import ApiServer

from scenes import feature_scene
from service.settings import Settings
from worker.queue import JOB_SECONDS_BUCKETS, Queue


def _farm(values: dict[str, float]) -> dict[str, float]:
    """The farm-wide numbers (not this process's own: process_*, python_*), but the live
    workers (heartbeats expire with time: the test's worker has stopped)."""
    return {k: v for k, v in values.items()
            if k.startswith("rayfarm_") and k != "rayfarm_workers_alive"}  # fmt: skip


@pytest.fixture
def settings(redis_server, redis_client, tmp_path):
    return Settings(redis_url=redis_server.url, data_dir=tmp_path, default_tile=TILE,
                    assemble_interval_s=0.05)  # fmt: skip


def test_job_counters_duration_and_tile_states_survive_an_api_restart(
    settings, queue: Queue, start_worker
):
    first = ApiServer(settings).start()
    try:
        with first.client() as api:
            done = submit(api, feature_scene(32, 16), tile_size=16)  # 2 tiles
            start_worker(max_tiles=2).join(60)
            wait_status(api, done["id"])
            cancelled = submit(api, feature_scene(32, 16), tile_size=16)
            failed = submit(api, feature_scene(32, 16), tile_size=16)
            live = submit(api, feature_scene(48, 16), tile_size=16)  # 3 tiles, one leased
            assert api.post(f"/api/v1/jobs/{cancelled['id']}/cancel").status_code == 200
            tile = queue.take_new("test", [failed["id"]])
            queue.dead_letter(tile, "test", "a tile that cannot be rendered")
            assert queue.take_new("test", [live["id"]]) is not None
            seen = metric_values(api.get("/metrics").text)
        rec = queue.job(done["id"])
        seconds = rec["finished_at"] - rec["created_at"]
        assert seen["rayfarm_jobs_submitted_total"] == 4
        assert seen['rayfarm_jobs_finished_total{status="done"}'] == 1
        assert seen['rayfarm_jobs_finished_total{status="failed"}'] == 1
        assert seen['rayfarm_jobs_finished_total{status="cancelled"}'] == 1
        assert seen["rayfarm_job_seconds_count"] == 1
        # as Lua subtracted; HINCRBYFLOAT keeps 17 digits after the point (%.17Lf): 5e-18 at most
        assert seen["rayfarm_job_seconds_sum"] == pytest.approx(seconds, rel=0, abs=1e-17)
        for le in JOB_SECONDS_BUCKETS:
            assert seen[f'rayfarm_job_seconds_bucket{{le="{le}"}}'] == (seconds <= le)
        assert seen['rayfarm_tiles{state="queued"}'] == 2
        assert seen['rayfarm_tiles{state="rendering"}'] == 1
        assert seen["rayfarm_queue_depth"] == 3
        assert seen["rayfarm_tiles_done_total"] == 2 and seen["rayfarm_dead_letters_total"] == 1
        # this process's own metrics, as prometheus-client's default registry has them
        assert seen["process_cpu_seconds_total"] > 0 and seen["process_resident_memory_bytes"] > 0
        assert any(k.startswith("python_info{") for k in seen)
        assert any(k.startswith("python_gc_objects_collected_total{") for k in seen)
        # a second API process reports the very same farm numbers
        second = ApiServer(settings.model_copy(update={"assembler": False})).start()
        try:
            with second.client() as other:
                assert _farm(metric_values(other.get("/metrics").text)) == _farm(seen)
        finally:
            second.stop()
    finally:
        first.stop()
    again = ApiServer(settings).start()  # the API restarted: the counters go on
    try:
        with again.client() as api:
            assert _farm(metric_values(api.get("/metrics").text)) == _farm(seen)
            submit(api, feature_scene(16, 16), tile_size=16)
            after = metric_values(api.get("/metrics").text)
        assert after["rayfarm_jobs_submitted_total"] == 5
    finally:
        again.stop()
