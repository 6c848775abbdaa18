"""Operating jobs through the real API (farm-api.md "Operating jobs", issue 14): pause and
resume, priority and name changed after submission, retry of a failed job, drain of a worker,
and the task view. Real workers (threads here, processes in tests/farm/test_controls_farm.py),
the private Redis, httpx over TCP."""

from __future__ import annotations

import time

import numpy as np
from api_client import DEADLINE_S, TILE, decode_image, reference, submit, wait_status

from scenes import feature_scene


def slow(width: int = 64, height: int = 48, spp: int = 16) -> dict:
    doc = feature_scene(width, height)
    doc["image"]["spp"] = spp
    return doc


def status(api, job: str) -> dict:
    return api.get(f"/api/v1/jobs/{job}").json()


def test_a_paused_job_gets_no_tile_while_another_renders_and_resumes_bit_identical(
    api, queue, start_worker
):
    doc_a, doc_b = slow(), feature_scene(32, 24)
    a = submit(api, doc_a, priority=5)["id"]
    r = api.post(f"/api/v1/jobs/{a}/pause")
    assert r.status_code == 200 and r.json()["status"] == "paused"
    b = submit(api, doc_b)["id"]  # lower priority, but a is paused
    start_worker()
    wait_status(api, b)
    assert status(api, a)["status"] == "paused" and status(api, a)["tiles_done"] == 0
    assert queue.committed_count(a) == 0  # no tile of the paused job was taken
    assert api.post(f"/api/v1/jobs/{a}/pause").status_code == 409  # paused already
    assert api.delete(f"/api/v1/jobs/{a}").status_code == 409  # not finished
    r = api.post(f"/api/v1/jobs/{a}/resume")
    assert r.status_code == 200 and r.json()["status"] == "queued"  # it never started
    wait_status(api, a)
    img = api.get(f"/api/v1/jobs/{a}/image", params={"format": "exr"}).content
    np.testing.assert_array_equal(decode_image(img, ".exr"), reference(doc_a))
    assert api.post(f"/api/v1/jobs/{a}/resume").status_code == 409  # done, not paused


def test_pausing_a_rendering_job_lets_its_running_tiles_finish(api, queue, start_worker):
    job = submit(api, slow(96, 72, spp=64))["id"]
    start_worker()
    deadline = time.monotonic() + DEADLINE_S
    while status(api, job)["tiles_done"] < 2:
        assert time.monotonic() < deadline
        time.sleep(0.02)
    r = api.post(f"/api/v1/jobs/{job}/pause")
    assert r.status_code == 200, r.text
    time.sleep(1.5)  # the tile being rendered when it was paused commits, then nothing more
    done = status(api, job)["tiles_done"]
    time.sleep(1.0)
    assert status(api, job)["tiles_done"] == done < status(api, job)["tiles_total"]
    r = api.post(f"/api/v1/jobs/{job}/resume")
    assert r.json()["status"] == "rendering"
    assert api.post(f"/api/v1/jobs/{job}/cancel").status_code == 200  # a live job cancels


def test_priority_changed_after_submission_applies_to_the_next_tile(api, queue, start_worker):
    first = submit(api, feature_scene(32, 24), priority=10)["id"]
    second = submit(api, feature_scene(32, 24), priority=0)["id"]
    r = api.patch(f"/api/v1/jobs/{second}", json={"priority": 20, "name": "urgent"})
    assert r.status_code == 200
    assert (r.json()["priority"], r.json()["name"]) == (20, "urgent")
    start_worker(max_tiles=1).join(DEADLINE_S)
    assert (queue.committed_count(second), queue.committed_count(first)) == (1, 0)
    bad = [
        ({}, "body"),
        ({"priority": 5000}, "body.priority"),
        ({"colour": 1}, "body.colour"),
        ({"name": "x" * 201}, "body.name"),
    ]
    for body, loc in bad:
        r = api.patch(f"/api/v1/jobs/{second}", json=body)
        assert r.status_code == 422 and r.json()["errors"][0]["loc"] == loc, (body, r.text)
    assert api.patch("/api/v1/jobs/0123456789ab", json={"priority": 1}).status_code == 404
    assert api.patch("/api/v1/jobs/nope:pixels", json={"priority": 1}).status_code == 404


def test_retry_puts_a_failed_jobs_dead_letters_back_and_it_finishes_bit_identical(
    api, queue, start_worker
):
    doc = feature_scene(48, 36)
    job = submit(api, doc)["id"]
    start_worker(max_tiles=3).join(DEADLINE_S)  # three tiles committed
    tile = queue.take_new("faulty", [job])  # a worker fault on the next: dead-lettered
    queue.dead_letter(tile, "faulty", "tile 3: boom")
    rec = status(api, job)
    assert rec["status"] == "failed" and "boom" in rec["error"]
    detail = api.get(f"/api/v1/jobs/{job}/tiles", params={"detail": "true"}).json()["tiles"]
    failed = [t for t in detail if t["state"] == "failed"]
    assert [(t["tile"], t["worker"], t["error"]) for t in failed] == [
        (tile.tile, "faulty", "tile 3: boom")]  # fmt: skip
    assert sum(t["state"] == "done" for t in detail) == 3
    r = api.post(f"/api/v1/jobs/{job}/retry")
    assert r.status_code == 200 and r.json()["status"] == "rendering" and r.json()["error"] is None
    assert api.post(f"/api/v1/jobs/{job}/retry").status_code == 409  # not failed any more
    start_worker(name="after-retry")
    wait_status(api, job)
    img = api.get(f"/api/v1/jobs/{job}/image", params={"format": "exr"}).content
    np.testing.assert_array_equal(decode_image(img, ".exr"), reference(doc))
    detail = api.get(f"/api/v1/jobs/{job}/tiles", params={"detail": "true"}).json()["tiles"]
    assert all(t["state"] == "done" and t["seconds"] > 0 for t in detail)
    again = next(t for t in detail if t["tile"] == tile.tile)
    assert (again["worker"], again["attempts"], again["error"]) == ("after-retry", 1,
                                                                   "tile 3: boom")  # fmt: skip


def test_the_task_view_lists_every_tile(api, queue, start_worker):
    job = submit(api, feature_scene(40, 30))  # 3 x 2 tiles of 16
    jid = job["id"]
    plain = api.get(f"/api/v1/jobs/{jid}/tiles").json()
    assert "tiles" not in plain
    detail = api.get(f"/api/v1/jobs/{jid}/tiles", params={"detail": "true"}).json()["tiles"]
    assert [t["tile"] for t in detail] == list(range(6))
    assert detail[0]["rect"] == [0, 0, TILE, TILE] and detail[5]["rect"] == [32, 16, 40, 30]
    assert {t["state"] for t in detail} == {"queued"} and {t["attempts"] for t in detail} == {0}
    taken = queue.take_new("someone", [jid])
    detail = api.get(f"/api/v1/jobs/{jid}/tiles", params={"detail": "true"}).json()["tiles"]
    row = detail[taken.tile]
    assert (row["state"], row["worker"], row["attempts"]) == ("rendering", "someone", 1)
    start_worker(name="w")
    wait_status(api, jid, timeout=DEADLINE_S)


def test_drain_stops_a_worker_after_its_tile(api, farm, queue, start_worker):
    server, _ = farm
    job = submit(api, slow(128, 96, spp=512))["id"]  # 48 tiles, about 4 s of work
    thread = start_worker(name="drained")
    deadline = time.monotonic() + DEADLINE_S
    while not [w for w in queue.workers() if w["id"] == "drained"] or not status(api, job)[
            "tiles_done"]:  # fmt: skip
        assert time.monotonic() < deadline
        time.sleep(0.02)
    r = api.post("/api/v1/workers/drained/drain")
    assert r.status_code == 200 and r.json()["draining"] is True
    thread.join(DEADLINE_S)
    assert not thread.is_alive()  # it finished its tile and exited
    (gone,) = [w for w in api.get("/api/v1/workers").json() if w["id"] == "drained"]
    assert gone["alive"] is False and gone["tiles_done"] >= 1
    assert status(api, job)["tiles_done"] < 48  # it stopped long before the job's end
    assert api.post("/api/v1/workers/drained/drain").status_code == 409  # not running
    assert api.post("/api/v1/workers/nobody/drain").status_code == 404
    assert api.post("/api/v1/workers/..%2Frf:jobs/drain").status_code == 404
    bob = server.client(token=server.user_token("bob"))
    assert bob.post("/api/v1/workers/drained/drain").status_code == 403


def test_another_users_job_cannot_be_operated(api, farm):
    server, _ = farm
    job = submit(api, feature_scene(16, 16))["id"]
    with server.client(token=server.user_token("mallory")) as other:
        ops = [
            ("POST", "pause", None),
            ("POST", "resume", None),
            ("POST", "retry", None),
            ("PATCH", "", {"priority": 1}),
        ]
        for method, path, body in ops:
            url = f"/api/v1/jobs/{job}" + (f"/{path}" if path else "")
            r = other.request(method, url, json=body)
            assert r.status_code == 404, (method, path, r.text)
        assert other.get(f"/api/v1/jobs/{job}/tiles", params={"detail": "true"}).status_code == 404
    assert status(api, job)["status"] == "queued" and status(api, job)["priority"] == 0


def test_a_job_pushed_aside_says_what_it_is_queued_behind(api, farm, queue):
    low = submit(api, feature_scene(32, 24), priority=0)["id"]
    assert status(api, low)["queued_behind"] is None  # alone: nobody ahead
    high = submit(api, feature_scene(32, 24), priority=5)["id"]
    rec = status(api, low)
    assert rec["queued_behind"] == high and rec["eta_s"] is None
    assert status(api, high)["queued_behind"] is None
    listed = {j["id"]: j["queued_behind"] for j in api.get("/api/v1/jobs").json()}
    assert listed == {low: high, high: None}
    api.post(f"/api/v1/jobs/{high}/pause")  # out of the workers' way
    assert status(api, low)["queued_behind"] is None
    api.post(f"/api/v1/jobs/{high}/resume")
    server, _ = farm
    with server.client(token=server.user_token("carol")) as carol:
        mine = submit(carol, feature_scene(32, 24), priority=-1)["id"]
        assert carol.get(f"/api/v1/jobs/{mine}").json()["queued_behind"] == "another job"
    while (t := queue.take_new("w", [high])) is not None:  # every tile of high taken
        del t
    assert status(api, low)["queued_behind"] is None  # nothing left ahead to take
