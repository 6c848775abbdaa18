"""The HTTP API as clients use it: a real uvicorn server on loopback, the private Redis, real
worker threads, httpx over TCP.

One server serves the whole module (its assembler polls fast); each test starts from an empty
Redis (the `redis_client` fixture flushes it) and starts the workers it needs.

Uploads with files, and bad uploads: test_api_uploads.py.
"""

from __future__ import annotations

import json
import threading

import httpx
import numpy as np
import pytest
from api_client import (
    DEADLINE_S,
    TILE,
    decode_image,
    metric_values,
    read_sse,
    reference,
    submit,
    wait_status,
)
from farm_harness import ApiServer

from scenes import feature_scene
from service.settings import Settings
from tracer.imageio import linear_to_srgb8, read_image
from worker.redis_server import free_port


# -- a job from submission to image ---------------------------------------------------------------
def test_job_end_to_end(api, farm, queue, start_worker):
    server, settings = farm
    doc = feature_scene(48, 36)
    r = api.post("/api/v1/jobs", json=doc, params={"name": "features", "priority": 5})
    assert r.status_code == 201, r.text
    job = r.json()
    assert r.headers["location"] == f"/api/v1/jobs/{job['id']}"
    assert job["status"] == "queued" and job["tiles_total"] == 9 and job["tiles_done"] == 0
    assert (job["width"], job["height"], job["tile_size"], job["priority"]) == (48, 36, TILE, 5)
    assert job["progress"] == 0 and job["eta_s"] is None and job["error"] is None
    assert job["created_at"].endswith("Z") and job["started_at"] is None
    jid = job["id"]

    live: list = []  # an SSE client connected before any tile is rendered
    path = f"/api/v1/jobs/{jid}/events"
    reader = threading.Thread(target=lambda: live.extend(read_sse(server, path)))
    reader.start()

    # nothing rendered yet: the preview is the checkerboard
    r = api.get(f"/api/v1/jobs/{jid}/preview.png")
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    assert r.content.startswith(b"\x89PNG")
    assert api.get(f"/api/v1/jobs/{jid}/image", params={"format": "png"}).status_code == 409

    # four tiles, then the preview shows them: part of the image is rendered
    start_worker(max_tiles=4, name="first").join(DEADLINE_S)
    mid = api.get(f"/api/v1/jobs/{jid}")
    assert mid.json()["status"] == "rendering" and mid.json()["tiles_done"] == 4
    assert 0 < mid.json()["progress"] < 1 and mid.json()["eta_s"] is not None
    r = api.get(f"/api/v1/jobs/{jid}/image", params={"format": "exr"})
    assert r.status_code == 409
    assert r.json()["status"] == "rendering" and "44%" in r.json()["detail"]
    preview_mid = _png(api.get(f"/api/v1/jobs/{jid}/preview.png").content)
    ref = reference(doc)
    srgb = linear_to_srgb8(ref)
    first_rows = srgb[:TILE]  # tiles 0..2 are the top row, all rendered
    assert np.array_equal(preview_mid[:TILE], first_rows)
    assert not np.array_equal(preview_mid[TILE * 2 :], srgb[TILE * 2 :])

    start_worker(name="second")
    done = wait_status(api, jid)
    assert done["tiles_done"] == 9 and done["progress"] == 1 and done["eta_s"] is None
    assert done["finished_at"] and done["started_at"] and done["stats"]["rays"] > 0
    assert done["stats"]["worker_seconds"] > 0

    # the image, bit for bit the same as rendering in this process
    r = api.get(f"/api/v1/jobs/{jid}/image", params={"format": "exr"})
    assert r.status_code == 200 and r.headers["content-type"] == "image/x-exr"
    exr = decode_image(r.content, ".exr")
    assert exr.dtype == np.float32 and np.array_equal(exr, ref)
    r = api.get(f"/api/v1/jobs/{jid}/image")  # png by default
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    assert np.array_equal(_png(r.content), srgb)
    assert np.array_equal(_png(api.get(f"/api/v1/jobs/{jid}/preview.png").content), srgb)
    assert api.get(f"/api/v1/jobs/{jid}/image", params={"format": "tiff"}).status_code == 400
    _, meta = read_image(settings.data_dir / "jobs" / jid / "image.exr")
    assert meta["rayfarm:scene_hash"] == done["scene"] and meta["rayfarm:spp"] == 1

    # the live SSE stream saw every tile and ended after `done`
    reader.join(DEADLINE_S)
    assert not reader.is_alive()
    events = read_sse(server, f"/api/v1/jobs/{jid}/events")
    assert live == events
    tiles = [data for _, kind, data in events if kind == "tile"]
    assert sorted(t["tile"] for t in tiles) == list(range(9))
    assert [t["tiles_done"] for t in tiles] == list(range(1, 10))
    assert tiles[0]["rect"] == [0, 0, 16, 16] and tiles[0]["worker"] == "first"
    statuses = [data["status"] for _, kind, data in events if kind == "status"]
    assert statuses == ["queued", "rendering", "done"]
    assert events[-1][1:] == ("status", {"status": "done", "error": None})
    # resuming after the fifth event gives exactly the events after it
    resumed = read_sse(server, f"/api/v1/jobs/{jid}/events", last_id=events[4][0])
    assert resumed == events[5:]
    assert read_sse(server, f"/api/v1/jobs/{jid}/events", last_id=events[-1][0]) == []

    # a newer job is listed first
    other = submit(api, feature_scene(16, 16), tile_size=8)
    listed = api.get("/api/v1/jobs").json()
    assert [j["id"] for j in listed] == [other["id"], jid]
    assert [j["id"] for j in api.get("/api/v1/jobs", params={"offset": 1}).json()] == [jid]
    wait_status(api, other["id"])

    # workers, metrics, health
    workers = {w["id"]: w for w in api.get("/api/v1/workers").json()}
    assert workers["second"]["alive"] and not workers["first"]["alive"]
    assert workers["first"]["current"] is None  # (its counters are as of its last heartbeat)
    assert workers["second"]["last_heartbeat"].endswith("Z") and workers["second"]["pid"]
    metrics = api.get("/metrics")
    assert metrics.status_code == 200 and metrics.headers["content-type"].startswith("text/plain")
    values = metric_values(metrics.text)
    assert values["rayfarm_tiles_done_total"] == 9 + 4  # both jobs' tiles
    assert values['rayfarm_tile_seconds_bucket{le="+Inf"}'] == 13
    assert values["rayfarm_tile_seconds_count"] == 13
    assert values["rayfarm_queue_depth"] == 0 and values["rayfarm_workers_alive"] == 1
    assert values["rayfarm_dead_letters_total"] == 0
    assert values['rayfarm_jobs{status="done"}'] == 2
    assert values['rayfarm_jobs{status="queued"}'] == 0
    assert "rayfarm_tile_seconds_sum" in values
    assert api.get("/healthz").json() == {"redis": "ok"}
    assert api.get("/api/v1/healthz").status_code == 200


def _png(data: bytes) -> np.ndarray:
    return decode_image(data, ".png")


def test_events_resume_with_last_event_id_after_the_api_restarts(
    redis_server, redis_client, tmp_path, start_worker
):
    settings = Settings(redis_url=redis_server.url, data_dir=tmp_path, default_tile=TILE,
                        assemble_interval_s=0.05, keepalive_s=1.0)  # fmt: skip
    first = ApiServer(settings).start()
    job = httpx.post(
        f"{first.url}/api/v1/jobs", json=feature_scene(48, 36), headers=first.headers
    ).json()
    path = f"/api/v1/jobs/{job['id']}/events"
    start_worker(max_tiles=3).join(DEADLINE_S)
    seen = read_sse(first, path, max_events=5)  # queued, rendering, 3 tiles
    assert [kind for _, kind, _ in seen] == ["status", "status", "tile", "tile", "tile"]
    first.stop()

    second = ApiServer(settings).start()
    try:
        start_worker(name="after-restart")
        rest = read_sse(second, path, last_id=seen[-1][0])
    finally:
        second.stop()
    tiles = [d["tile"] for _, kind, d in seen + rest if kind == "tile"]
    assert sorted(tiles) == list(range(9))  # none missed, none twice
    assert rest[-1][1:] == ("status", {"status": "done", "error": None})
    assert [k for _, k, _ in rest].count("status") == 1


def test_settings_from_the_environment(tmp_path):
    env = {"REDIS_URL": "redis://example:1/2", "RAYFARM_DATA": str(tmp_path),
           "RAYFARM_MAX_UPLOAD_BYTES": "10", "RAYFARM_MAX_UNPACKED_BYTES": "20",
           "RAYFARM_MAX_ZIP_ENTRIES": "3", "RAYFARM_DEFAULT_TILE": "32",
           "RAYFARM_ASSEMBLER": "0"}  # fmt: skip
    s = Settings.from_env(env)
    assert (s.redis_url, s.data_dir, s.max_upload_bytes, s.max_unpacked_bytes) == (
        "redis://example:1/2", tmp_path, 10, 20)  # fmt: skip
    assert (s.max_zip_entries, s.default_tile, s.assembler) == (3, 32, False)
    d = Settings.from_env({})
    assert (d.max_upload_bytes, d.max_unpacked_bytes, d.max_zip_entries) == (64 << 20, 256 << 20,
                                                                            1000)  # fmt: skip
    assert d.default_tile == 64 and d.assembler and d.redis_url == "redis://127.0.0.1:6379/0"
    with pytest.raises(ValueError):
        Settings.from_env({"RAYFARM_DEFAULT_TILE": "0"})


# -- cancelling and deleting -------------------------------------------------------------------
def test_cancel_and_delete(api, farm, queue):
    server, settings = farm
    job = submit(api, feature_scene(256, 192))  # 192 tiles, and no worker running
    jid = job["id"]
    assert queue.queue_depth() == 192
    r = api.delete(f"/api/v1/jobs/{jid}")
    assert r.status_code == 409 and "cancel it first" in r.json()["detail"]

    r = api.post(f"/api/v1/jobs/{jid}/cancel")
    assert r.status_code == 200 and r.json()["status"] == "cancelled"
    assert r.json()["finished_at"] is not None
    assert queue.queue_depth() == 0 and queue.active_jobs() == []
    r = api.get(f"/api/v1/jobs/{jid}/image", params={"format": "exr"})
    assert r.status_code == 409 and r.json()["status"] == "cancelled"
    assert api.post(f"/api/v1/jobs/{jid}/cancel").status_code == 409
    events = read_sse(server, f"/api/v1/jobs/{jid}/events")
    assert [d["status"] for _, _, d in events] == ["queued", "cancelled"]
    assert api.get(f"/api/v1/jobs/{jid}/preview.png").status_code == 200

    assert api.delete(f"/api/v1/jobs/{jid}").status_code == 204
    r = api.get(f"/api/v1/jobs/{jid}")
    assert r.status_code == 404 and jid in r.json()["detail"]
    assert api.delete(f"/api/v1/jobs/{jid}").status_code == 404
    assert api.post(f"/api/v1/jobs/{jid}/cancel").status_code == 404
    assert api.get(f"/api/v1/jobs/{jid}/events").status_code == 404
    assert api.get(f"/api/v1/jobs/{jid}/preview.png").status_code == 404
    assert queue.job_ids() == []


def test_delete_removes_the_image_files(api, farm, start_worker):
    _, settings = farm
    start_worker()
    job = submit(api, feature_scene(16, 16))
    wait_status(api, job["id"])
    folder = settings.data_dir / "jobs" / job["id"]
    assert (folder / "image.exr").is_file() and (folder / "image.png").is_file()
    assert api.delete(f"/api/v1/jobs/{job['id']}").status_code == 204
    assert not folder.exists()
    assert api.get(f"/api/v1/jobs/{job['id']}/image").status_code == 404


# -- the rest ----------------------------------------------------------------------------------
def test_unknown_job_is_404_with_a_message(api):
    for path in ("", "/image", "/preview.png", "/events", "/tiles"):
        r = api.get(f"/api/v1/jobs/0123456789ab{path}")
        assert r.status_code == 404 and "0123456789ab" in r.json()["detail"]


def test_farm_events_stream_job_status_changes(api, farm):
    server, _ = farm
    got: list = []
    started = threading.Event()

    def read():
        with httpx.stream(
            "GET", server.url + "/api/v1/events", headers=server.headers, timeout=DEADLINE_S
        ) as r:
            lines = r.iter_lines()
            for line in lines:
                if line.startswith("retry:"):  # sent once the stream's "now" is fixed
                    started.set()
                if line.startswith("data:"):
                    got.append(json.loads(line[5:]))
                    if got[-1]["status"] == "cancelled":
                        return

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    assert started.wait(DEADLINE_S)  # the stream starts from "now": submit after that
    job = submit(api, feature_scene(16, 16))
    api.post(f"/api/v1/jobs/{job['id']}/cancel")
    reader.join(DEADLINE_S)
    assert got == [{"status": "queued", "error": None, "job": job["id"]},
                   {"status": "cancelled", "error": None, "job": job["id"]}]  # fmt: skip


def test_docs_dashboard_and_openapi(api):
    assert api.get("/docs").status_code == 200
    paths = api.get("/openapi.json").json()["paths"]
    for path in ("/api/v1/jobs", "/api/v1/jobs/{job_id}", "/api/v1/jobs/{job_id}/image",
                 "/api/v1/jobs/{job_id}/preview.png", "/api/v1/jobs/{job_id}/events",
                 "/api/v1/jobs/{job_id}/cancel", "/api/v1/jobs/{job_id}/tiles",
                 "/api/v1/workers", "/api/v1/events",
                 "/healthz", "/metrics"):  # fmt: skip
        assert path in paths
    page = api.get("/")
    assert page.status_code == 200 and "text/html" in page.headers["content-type"]
    assert '<script type="module" src="/dashboard/app.js">' in page.text
    js = api.get("/dashboard/app.js")
    assert js.status_code == 200 and js.headers["content-type"].startswith("text/javascript")
    sse = api.get("/dashboard/api.js")
    assert sse.status_code == 200 and "new EventSource(url)" in sse.text


def test_healthz_is_503_without_redis(tmp_path):
    dead = f"redis://127.0.0.1:{free_port()}/0"  # nothing listens there
    server = ApiServer(Settings(redis_url=dead, data_dir=tmp_path, assembler=False)).start(
        healthy=False
    )
    try:
        r = httpx.get(f"{server.url}/healthz", timeout=10)
        assert r.status_code == 503 and r.json()["redis"] == "unreachable"
        bearer = {"Authorization": f"Bearer {server.token}"}  # (Redis holds no tokens: down)
        assert httpx.get(f"{server.url}/metrics", headers=bearer, timeout=10).status_code == 503
    finally:
        server.stop()


def test_tiles_snapshot_then_events_from_replay_from(api, farm, queue):
    """GET /jobs/{id}/tiles lists the committed tiles however long ago their events were
    trimmed from the capped stream, and ?last_event_id= (what the dashboard sends on a new
    connection, where no browser sends Last-Event-ID) starts the stream after that id. Tiles
    are taken and committed here, as a worker would."""
    server, _ = farm
    job = submit(api, feature_scene(32, 32), tile_size=16)  # 4 tiles
    empty = api.get(f"/api/v1/jobs/{job['id']}/tiles").json()
    assert empty["tiles_total"] == 4 and empty["done"] == []
    for _ in range(2):
        tile = queue.take_new("w1", [job["id"]])
        h, w = tile.y1 - tile.y0, tile.x1 - tile.x0
        assert queue.commit(tile, "w1", bytes(12 * h * w), 1, 0.01) == "committed"
    first_two = sorted(queue.committed_tiles(job["id"]))
    queue.r.xtrim(f"rf:job:{job['id']}:events", maxlen=0)  # as the cap does on a huge job
    snap = api.get(f"/api/v1/jobs/{job['id']}/tiles").json()
    assert snap["done"] == first_two and snap["replay_from"] == "0-0"
    tile = queue.take_new("w1", [job["id"]])
    assert queue.commit(tile, "w1", bytes(12 * 16 * 16), 1, 0.01) == "committed"
    events = read_sse(server, f"/api/v1/jobs/{job['id']}/events", max_events=1)
    assert [(e, d["tile"]) for _, e, d in events] == [("tile", tile.tile)]
    since = events[0][0]
    last = queue.take_new("w1", [job["id"]])
    assert queue.commit(last, "w1", bytes(12 * 16 * 16), 1, 0.01) == "committed"
    later = read_sse(server, f"/api/v1/jobs/{job['id']}/events?last_event_id={since}")
    assert [d["tile"] for _, e, d in later if e == "tile"] == [last.tile]
    snap = api.get(f"/api/v1/jobs/{job['id']}/tiles").json()
    assert snap["done"] == [0, 1, 2, 3]
    tile_ms = int(next(i for i, e, _ in reversed(later) if e == "tile").split("-")[0])
    replay_ms = int(snap["replay_from"].split("-")[0])  # 10 s before the newest event
    assert tile_ms - 10_000 <= replay_ms <= tile_ms - 9_000, (tile_ms, snap["replay_from"])
