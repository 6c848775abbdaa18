"""The HTTP API as clients use it: a real uvicorn server on loopback, the private Redis, real
worker threads, httpx over TCP.

One server serves the whole module (its assembler polls fast); each test starts from an empty
Redis (the `redis_client` fixture flushes it) and starts the workers it needs.
"""

from __future__ import annotations

import io
import json
import tempfile
import threading
import time
import zipfile
from pathlib import Path

import httpx
import numpy as np
import pytest
from farm_harness import ApiServer

from scenes import feature_scene
from service.settings import Settings
from tracer.imageio import linear_to_srgb8, read_image
from tracer.loading import load_scene
from tracer.render import render_image
from tracer.world import World
from worker.loop import Worker, WorkerConfig
from worker.queue import Queue
from worker.redis_server import free_port

TILE = 16
UPLOAD_LIMIT = 2 << 20  # lowered so that the 413 test stays small
UNPACKED_LIMIT = 8 << 20
DEADLINE_S = 30.0

# A unit cube as OBJ, 12 triangles, written by hand.
CUBE_OBJ = b"""v -0.5 -0.5 -0.5
v 0.5 -0.5 -0.5
v 0.5 0.5 -0.5
v -0.5 0.5 -0.5
v -0.5 -0.5 0.5
v 0.5 -0.5 0.5
v 0.5 0.5 0.5
v -0.5 0.5 0.5
f 1 3 2
f 1 4 3
f 5 6 7
f 5 7 8
f 1 2 6
f 1 6 5
f 4 7 3
f 4 8 7
f 1 5 8
f 1 8 4
f 2 3 7
f 2 7 6
"""


# -- the server --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def farm(redis_server, tmp_path_factory):
    settings = Settings(
        redis_url=redis_server.url,
        data_dir=tmp_path_factory.mktemp("rayfarm-data"),
        max_upload_bytes=UPLOAD_LIMIT,
        max_unpacked_bytes=UNPACKED_LIMIT,
        max_zip_entries=50,
        default_tile=TILE,
        assemble_interval_s=0.05,
        keepalive_s=2.0,
    )
    server = ApiServer(settings).start()
    yield server, settings
    server.stop()


@pytest.fixture
def api(farm, redis_client):
    """An httpx client of the running API, on a flushed Redis."""
    server, _ = farm
    with server.client() as client:
        yield client


@pytest.fixture
def start_worker(redis_server, redis_client):
    """start_worker(max_tiles=None) runs a real Worker in a thread; all are stopped at the end."""
    running: list[tuple[Worker, threading.Thread]] = []

    def start(max_tiles: int | None = None, name: str = "test-worker") -> threading.Thread:
        w = Worker(Queue.from_url(redis_server.url),
                   WorkerConfig(lease_ms=2000, heartbeat_s=0.5, name=name))  # fmt: skip
        t = threading.Thread(target=w.run, kwargs={"max_tiles": max_tiles}, daemon=True)
        t.start()
        running.append((w, t))
        return t

    yield start
    for w, t in running:
        w.stop()
        t.join(10)


# -- helpers -----------------------------------------------------------------------------------
def wait_status(api: httpx.Client, job: str, statuses=("done",), timeout: float = DEADLINE_S):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        body = api.get(f"/api/v1/jobs/{job}").json()
        if body["status"] in statuses:
            return body
        if body["status"] in ("failed", "cancelled") and body["status"] not in statuses:
            raise AssertionError(f"job {job} ended {body['status']}: {body['error']}")
        time.sleep(0.05)
    raise AssertionError(f"job {job} still {body['status']} after {timeout} s")


def read_sse(
    server: ApiServer,
    path: str,
    last_id: str | None = None,
    max_events: int | None = None,
    timeout: float = DEADLINE_S,
) -> list[tuple[str | None, str | None, dict]]:
    """Every (id, event, data) of an SSE stream until the server ends it (or max_events)."""
    headers = server.headers | ({"Last-Event-ID": last_id} if last_id else {})
    events, current = [], {}
    with httpx.stream("GET", server.url + path, headers=headers, timeout=timeout) as r:
        assert r.status_code == 200
        assert r.headers["content-type"].startswith("text/event-stream")
        for line in r.iter_lines():
            if not line:
                if "data" in current:
                    events.append((current.get("id"), current.get("event"),
                                   json.loads(current["data"])))  # fmt: skip
                    if len(events) == max_events:
                        break
                current = {}
            elif not line.startswith(":"):
                key, _, value = line.partition(":")
                current[key] = value.lstrip(" ")
    return events


def reference(doc: dict, base_dir: Path | None = None) -> np.ndarray:
    return render_image(World(load_scene(doc, base_dir=base_dir)), TILE)


def submit(api: httpx.Client, doc: dict, **params) -> dict:
    r = api.post("/api/v1/jobs", json=doc, params=params)
    assert r.status_code == 201, r.text
    return r.json()


def mesh_scene(width: int = 32, height: int = 24) -> dict:
    doc = feature_scene(width, height, max_depth=2)
    transform = {"scale": 0.8, "rotate_deg": [0, 30, 0], "translate": [0.3, 0.4, 2.0]}
    doc["objects"].append(
        {"type": "mesh", "path": "meshes/cube.obj", "smooth": False, "material": "red",
         "transform": transform}
    )  # fmt: skip
    return doc


def zip_of(entries: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in entries.items():
            zf.writestr(name, data)
    return buf.getvalue()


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
    exr = _decode(r.content, ".exr")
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
    values = _metrics(metrics.text)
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
    return _decode(data, ".png")


def _decode(data: bytes, suffix: str) -> np.ndarray:
    """The pixels of an image file's bytes (through tracer.imageio.read_image)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"image{suffix}"
        path.write_bytes(data)
        return read_image(path)[0]


def _metrics(text: str) -> dict[str, float]:
    out = {}
    for line in text.splitlines():
        if line and not line.startswith("#"):
            name, _, value = line.rpartition(" ")
            out[name] = float(value)
    return out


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


# -- uploads with files ------------------------------------------------------------------------
def test_multipart_and_zip_uploads_with_a_mesh(api, tmp_path, start_worker):
    doc = mesh_scene()
    scene_json = json.dumps(doc).encode()
    files = [("scene", ("scene.json", scene_json, "application/json")),
             ("assets", ("meshes/cube.obj", CUBE_OBJ, "application/octet-stream"))]  # fmt: skip
    r = api.post("/api/v1/jobs", files=files, data={"tile_size": "8", "name": "cube"})
    assert r.status_code == 201, r.text
    job = r.json()
    assert job["name"] == "cube" and job["tile_size"] == 8 and job["tiles_total"] == 12

    bundle = zip_of({"cube/scene.json": scene_json, "cube/meshes/cube.obj": CUBE_OBJ,
                     "cube/notes.txt": b"unused"})  # fmt: skip
    r = api.post("/api/v1/jobs", content=bundle, headers={"content-type": "application/zip"})
    assert r.status_code == 201, r.text
    zipped = r.json()
    assert zipped["scene"] == job["scene"] and zipped["name"] == "scene"  # same content, same id
    r = api.post("/api/v1/jobs", files={"scene": ("bundle.zip", bundle, "application/zip")})
    assert r.status_code == 201, r.text

    start_worker()
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "cube.obj").write_bytes(CUBE_OBJ)
    ref = reference(doc, base_dir=tmp_path)
    for jid in (job["id"], zipped["id"], r.json()["id"]):
        wait_status(api, jid)
        r = api.get(f"/api/v1/jobs/{jid}/image", params={"format": "exr"})
        assert np.array_equal(_decode(r.content, ".exr"), ref)


def test_yaml_upload(api):
    import yaml

    body = yaml.safe_dump(feature_scene(16, 16)).encode()
    r = api.post("/api/v1/jobs", content=body, headers={"content-type": "application/yaml"})
    assert r.status_code == 201, r.text


# -- bad uploads -------------------------------------------------------------------------------
def _bad_json(text: str):
    return {"content": text.encode(), "headers": {"content-type": "application/json"}}


def _bad_doc(**changes):
    doc = feature_scene(16, 16)
    for path, value in changes.items():
        *parents, leaf = path.split("__")
        node = doc
        for p in parents:
            node = node[int(p)] if isinstance(node, list) else node[p]
        node[leaf] = value
    return {"json": doc}


def _zip_body(entries: dict[str, bytes]):
    return {"content": zip_of(entries), "headers": {"content-type": "application/zip"}}


def _symlink_zip():
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("scene.json", json.dumps(feature_scene(16, 16)))
        info = zipfile.ZipInfo("meshes/cube.obj")
        info.external_attr = 0o120777 << 16  # a symlink
        zf.writestr(info, "/etc/passwd")
    return {"content": buf.getvalue(), "headers": {"content-type": "application/zip"}}


def _bomb():
    """A scene plus 64 MB of zeros that deflate to ~64 KB (the unpacked limit is 8 MiB)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("scene.json", json.dumps(feature_scene(16, 16)))
        with zf.open("zeros.bin", "w", force_zip64=True) as f:
            chunk = bytes(1 << 20)
            for _ in range(64):
                f.write(chunk)
    assert len(buf.getvalue()) < UPLOAD_LIMIT
    return {"content": buf.getvalue(), "headers": {"content-type": "application/zip"}}


def _oversized(chunked: bool):
    doc = feature_scene(16, 16)
    doc["objects"] += [{"type": "sphere", "center": [0, 0, -50 - i], "radius": 0.5,
                        "material": "red"} for i in range(40_000)]  # fmt: skip
    body = json.dumps(doc).encode()
    assert len(body) > UPLOAD_LIMIT
    if chunked:  # no Content-Length: the server counts while reading
        return {"content": iter([body[i : i + 65536] for i in range(0, len(body), 65536)]),
                "headers": {"content-type": "application/json"}}  # fmt: skip
    return {"content": body, "headers": {"content-type": "application/json"}}


BAD_UPLOADS = {
    "malformed json": (_bad_json('{"format": "rayfarm/scene@1",\n  "camera": }'), 422,
                       "document", "line 2"),
    "unknown field": (_bad_doc(camera__fovy=40), 422, "camera.fovy", "unknown key"),
    "nan": (_bad_json(json.dumps(feature_scene(16, 16)).replace('"fov_y_deg": 45',
                                                                 '"fov_y_deg": NaN')),
            422, "camera.fov_y_deg", "finite"),
    "missing material": (_bad_doc(objects__1__material="chrome"), 422, "objects.1.material",
                         "unknown material 'chrome'"),
    "zip with ..": (_zip_body({"scene.json": b"{}", "../evil": b"x"}), 400, "zip:../evil", ".."),
    "zip with absolute path": (_zip_body({"scene.json": b"{}", "/etc/evil": b"x"}), 400,
                               "zip:/etc/evil", "absolute"),
    "zip with backslash": (_zip_body({"scene.json": b"{}", "a\\b.obj": b"x"}), 400,
                           "zip:a\\b.obj", "backslash"),
    "zip with symlink": (_symlink_zip(), 400, "zip:meshes/cube.obj", "symbolic link"),
    "zip bomb": (_bomb(), 413, "zip:zeros.bin", "unpacks to more than"),
    "zip with too many entries": (_zip_body({f"f{i}.txt": b"" for i in range(60)}), 413, "zip",
                                  "entries"),
    "zip without a scene": (_zip_body({"a.obj": CUBE_OBJ}), 422, "zip", "no scene document"),
    "zip with two scenes": (_zip_body({"a.json": b"{}", "b.yaml": b"{}"}), 422, "zip",
                            "ambiguous"),
    "not a zip": ({"content": b"PK\x03\x04garbage", "headers": {"content-type":
                                                                "application/zip"}},
                  400, "zip", "zip"),
    "oversized body": (_oversized(chunked=False), 413, "body", "limit"),
    "oversized chunked body": (_oversized(chunked=True), 413, "body", "limit"),
    "mesh not uploaded": ({"files": {"scene": ("s.json", json.dumps(mesh_scene()).encode())}},
                          422, "objects.6.path", "'meshes/cube.obj' is referenced but was not "
                                                 "uploaded"),
    "unknown content type": ({"content": b"hello", "headers": {"content-type": "text/plain"}},
                             415, "scene", "unsupported scene format"),
    "unknown scene suffix": ({"files": {"scene": ("s.pov", b"#include")}}, 415, "scene",
                             "unsupported scene format"),
    "truncated nff": ({"files": {"scene": ("s.nff", b"v\nfrom 0 0 5\n")}}, 422, "line 1",
                      "invalid scene"),
    "asset outside the folder": ({"files": [("scene", ("s.json", b"{}")),
                                            ("assets", ("../x.obj", CUBE_OBJ))]}, 400,
                                 "assets:../x.obj", ".."),
    "missing scene part": ({"files": {"assets": ("a.obj", CUBE_OBJ)}}, 422, "scene", "scene"),
    "unknown part": ({"files": {"scene": ("s.json", b"{}")}, "data": {"tile": "8"}}, 422,
                     "tile", "unknown part"),
    "bad tile size": ({"json": feature_scene(16, 16), "params": {"tile_size": 0}}, 422,
                      "query.tile_size", "greater than or equal to 1"),
    "bad form priority": ({"files": {"scene": ("s.json", json.dumps(feature_scene(8, 8)))},
                           "data": {"priority": "high"}}, 422, "priority", "integer"),
    "not a mapping": (_bad_json("[1, 2, 3]"), 422, "document", "mapping"),
}  # fmt: skip


@pytest.mark.parametrize("case", list(BAD_UPLOADS))
def test_bad_upload_is_refused_and_nothing_is_queued(api, queue, case):
    request, status, loc, words = BAD_UPLOADS[case]
    before = queue.job_ids()
    r = api.post("/api/v1/jobs", **request)
    assert r.status_code == status, r.text
    body = r.json()
    assert words in body["detail"] or any(words in e["msg"] for e in body["errors"]), body
    assert loc in [e["loc"] for e in body["errors"]], body
    assert queue.job_ids() == before == []
    assert queue.queue_depth() == 0
    assert api.get("/healthz").status_code == 200  # still serving
    assert submit(api, feature_scene(8, 8))["status"] == "queued"


# -- the rest ----------------------------------------------------------------------------------
def test_unknown_job_is_404_with_a_message(api):
    for path in ("", "/image", "/preview.png", "/events", "/tiles"):
        r = api.get(f"/api/v1/jobs/0123456789ab{path}")
        assert r.status_code == 404 and "0123456789ab" in r.json()["detail"]


def test_farm_events_stream_job_status_changes(api, farm):
    server, _ = farm
    got: list = []

    def read():
        with httpx.stream(
            "GET", server.url + "/api/v1/events", headers=server.headers, timeout=DEADLINE_S
        ) as r:
            lines = r.iter_lines()
            for line in lines:
                if line.startswith("data:"):
                    got.append(json.loads(line[5:]))
                    if got[-1]["status"] == "cancelled":
                        return

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    time.sleep(0.3)  # the stream starts from "now"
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


NFF = b"""v
from 0 0 5
at 0 0 0
up 0 1 0
angle 40
hither 1
resolution 24 18
b 0.1 0.1 0.2
l 2 3 4
f 0.8 0.3 0.2 0.7 0.3 30 0 0
s 0 0 0 1
"""


def test_nff_upload_renders(api, start_worker):
    """NFF is accepted wherever a scene is (issue 5): read with the README's mapping."""
    r = api.post("/api/v1/jobs", files={"scene": ("ball.nff", NFF)}, data={"tile_size": "8"})
    assert r.status_code == 201, r.text
    job = r.json()
    assert (job["width"], job["height"], job["tiles_total"]) == (24, 18, 9)
    start_worker(max_tiles=9).join(DEADLINE_S)
    assert wait_status(api, job["id"])["status"] == "done"
    exr = api.get(f"/api/v1/jobs/{job['id']}/image", params={"format": "exr"})
    assert exr.status_code == 200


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
