"""Client input the API must refuse without harm (issue 12, findings 1, 2 and 9): malformed ids,
jobs past the cost limits, out-of-range query values, slow clients, temp paths in messages, and an
OpenAPI 422 that is the body the API really sends.

A real uvicorn server (tests/farm_harness.py's ApiServer) on the private Redis, with lowered
limits so that "just under the limit" stays cheap; no workers (jobs stay queued).
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import tempfile
import time

import httpx
import pytest
from farm_harness import ApiServer, submit

from scenes import feature_scene
from service.settings import Settings
from worker.queue import k_pixels
from worker.redis_server import free_port

LIMITS = dict(max_pixels=64 * 48, max_tiles=12, max_spp=16, max_depth=8, max_samples=64 * 48 * 8,
              max_live_jobs=3, max_farm_jobs=5, max_progressive_pixels=32 * 24,
              max_photons=1000)  # fmt: skip
BODY_TIMEOUT_S = 0.5


@pytest.fixture(scope="module")
def server(redis_server, tmp_path_factory):
    settings = Settings(redis_url=redis_server.url, data_dir=tmp_path_factory.mktemp("data"),
                        assembler=False, body_timeout_s=BODY_TIMEOUT_S, **LIMITS)  # fmt: skip
    api = ApiServer(settings).start()
    yield api
    api.stop()


@pytest.fixture
def api(server, redis_client):
    with server.client("/api/v1") as client:
        yield client


def snapshot(r) -> dict:
    """Every farm key (rf:*) with its serialized value: equal snapshots = nothing changed (the
    tokens' rfauth:* keys are left out: a request writes its token's last_used)."""
    return {k: r.dump(k) for k in sorted(r.keys("rf:*"))}


def doc(width=16, height=16, **image) -> dict:
    d = feature_scene(width, height)
    d["image"].update(image)
    return d


# -- finding 1: ids ----------------------------------------------------------------------------
MALFORMED = ["{id}:pixels", "{id}:tiles", "{id}:events", "{id}:done", "{id}x", "{ID}", "x" * 12,
             "*", "rf:jobs", " {id}", "0" * 5000]  # fmt: skip
ROUTES = [("GET", ""), ("DELETE", ""), ("POST", "/cancel"), ("GET", "/tiles"),
          ("GET", "/image"), ("GET", "/preview.png"), ("GET", "/events")]  # fmt: skip


def test_a_malformed_job_id_is_404_everywhere_and_touches_nothing(api, queue, redis_client):
    """DELETE /jobs/<live id>:pixels deleted that job's committed pixels (its key name was
    rf:job:<id>:pixels, a hash, so it passed for a job record); :tiles, :events, :done were 500s."""
    job = submit(queue, doc(), 8)
    queue.cancel(job)  # finished: a DELETE of it would be allowed, so only the id protects it
    redis_client.hset(k_pixels(job), "0", b"\0" * 12 * 64)
    before = snapshot(redis_client)
    for pattern in MALFORMED:
        bad = pattern.format(id=job, ID=job.upper())
        for method, tail in ROUTES:
            r = api.request(method, f"/jobs/{bad}{tail}")
            assert r.status_code == 404, (method, bad, tail, r.status_code, r.text[:200])
            body = r.json()
            assert body["errors"] == [{"loc": "path.id", "msg": "not found"}]
            assert len(body["detail"]) < 100  # a long id is not echoed whole
    assert snapshot(redis_client) == before
    assert api.get(f"/jobs/{job}").json()["status"] == "cancelled"


def status_of_stream(api: httpx.Client, path: str, **kw) -> tuple[int, dict | None]:
    """(status, JSON body of an error) without reading a 200 event stream to its end."""
    with api.stream("GET", path, **kw) as r:
        return r.status_code, (json.loads(r.read()) if r.status_code != 200 else None)


def test_a_malformed_event_id_is_422(api, queue):
    """Stream ids past 64 bits were passed to XREAD: Redis refused them inside the stream."""
    job = submit(queue, doc(), 8)
    for bad in ("99999999999999999999999-0", "18446744073709551616-0", "1-x", "abc"):
        for loc, kw in (("header.Last-Event-ID", {"headers": {"Last-Event-ID": bad}}),
                        ("query.last_event_id", {"params": {"last_event_id": bad}})):  # fmt: skip
            status, body = status_of_stream(api, f"/jobs/{job}/events", **kw)
            assert status == 422, (loc, bad)
            assert body["errors"][0]["loc"] == loc
    status, _ = status_of_stream(api, "/events", params={"last_event_id": "1-99999999999999999999"})
    assert status == 422
    assert status_of_stream(api, "/events", params={"last_event_id": "1-2"})[0] == 200


# -- finding 2: cost limits --------------------------------------------------------------------
def adaptive(max_spp: int) -> dict:
    d = doc()
    d["image"]["adaptive"] = {"min_spp": 2, "max_spp": max_spp, "threshold": 0.02}
    return d


OVER = [  # (document, query, the limit, the located field)
    (doc(1_000_000, 1_000_000), {"tile_size": 1024}, "max_pixels", "image.width"),
    (doc(65, 48), {}, "max_pixels", "image.width"),
    (doc(spp=1_000_000), {}, "max_spp", "image.spp"),
    (doc(spp=17), {}, "max_spp", "image.spp"),
    (adaptive(1_000_000_000), {}, "max_spp", "image.adaptive.max_spp"),
    (adaptive(17), {}, "max_spp", "image.adaptive.max_spp"),
    (doc(max_depth=9), {}, "max_depth", "image.max_depth"),
    (doc(64, 48), {"tile_size": 13}, "max_tiles", "tile_size"),  # 5 x 4 = 20 tiles
    (doc(64, 48, spp=9), {"tile_size": 16}, "max_samples", "image.spp"),
]
UNDER = [
    (doc(64, 48, spp=8, max_depth=8), {"tile_size": 16}),  # every limit met exactly
    (adaptive(16), {}),
]


@pytest.mark.parametrize(("body", "query", "limit", "loc"), OVER)
def test_a_job_past_a_limit_is_refused_and_nothing_is_stored(api, redis_client, body, query,
                                                             limit, loc):  # fmt: skip
    before = snapshot(redis_client)
    r = api.post("/jobs", json=body, params=query)
    assert r.status_code == 422, r.text
    got = r.json()
    assert (got["limit"], got["value"]) == (limit, LIMITS[limit])
    assert got["errors"][0]["loc"] == loc
    assert f"exceeds the server's limit {limit} = {LIMITS[limit]}" in got["errors"][0]["msg"]
    assert snapshot(redis_client) == before


@pytest.mark.parametrize(("body", "query"), UNDER)
def test_a_job_at_the_limits_is_accepted(api, body, query):
    r = api.post("/jobs", json=body, params=query)
    assert r.status_code == 201, r.text


def test_live_jobs_are_limited(api, redis_client):
    for _ in range(LIMITS["max_live_jobs"]):
        assert api.post("/jobs", json=doc()).status_code == 201
    before = snapshot(redis_client)
    r = api.post("/jobs", json=doc(8, 8))
    assert r.status_code == 422, r.text
    assert (r.json()["limit"], r.json()["value"]) == ("max_live_jobs", 3)
    assert snapshot(redis_client) == before
    job = api.get("/jobs").json()[0]["id"]
    assert api.post(f"/jobs/{job}/cancel").status_code == 200  # one less live job
    assert api.post("/jobs", json=doc(8, 8)).status_code == 201


def test_a_progressive_job_over_its_pixel_limit_is_refused(api, redis_client):
    """Its per-tile sums stay in Redis between passes: max_progressive_pixels bounds them."""
    before = snapshot(redis_client)
    r = api.post("/jobs", json=doc(40, 30), params={"progressive": "true"})
    assert r.status_code == 422
    assert (r.json()["limit"], r.json()["value"]) == ("max_progressive_pixels", 32 * 24)
    assert "a progressive job of width x height = 40 x 30 = 1200" in r.json()["detail"]
    assert snapshot(redis_client) == before
    assert api.post("/jobs", json=doc(32, 24), params={"progressive": "true"}).status_code == 201


def test_a_photon_map_over_the_limit_is_refused(api, redis_client):
    """The photon map is built once per job and kept in Redis: max_photons bounds it."""
    before = snapshot(redis_client)
    scene = doc(8, 8)
    scene["caustics"] = {"photons": 1001, "radius": 0.1}
    r = api.post("/jobs", json=scene)
    assert r.status_code == 422 and (r.json()["limit"], r.json()["value"]) == ("max_photons", 1000)
    assert r.json()["errors"][0]["loc"] == "caustics.photons"
    assert snapshot(redis_client) == before


def test_limits_endpoint_shows_the_settings(api):
    got = api.get("/limits").json()
    assert got["jobs"] == LIMITS
    assert got["uploads"] == {"max_upload_bytes": 64 << 20, "max_unpacked_bytes": 256 << 20,
                              "max_zip_entries": 1000}  # fmt: skip
    assert got["timeouts"]["body_timeout_s"] == BODY_TIMEOUT_S
    assert got["retention"] == {"job_ttl_s": 7 * 24 * 3600.0}  # the default: a week
    assert got["fields"] == {"tile_size": [1, 1024], "priority": [-1000, 1000]}


def test_default_limits_and_their_environment_variables():
    s = Settings()
    assert (s.max_pixels, s.max_tiles, s.max_spp, s.max_depth, s.max_samples, s.max_live_jobs) \
        == (8192 * 8192, 65_536, 4096, 64, 1 << 34, 1000)  # fmt: skip
    env = {"RAYFARM_MAX_PIXELS": "100", "RAYFARM_MAX_TILES": "7", "RAYFARM_MAX_SPP": "3",
           "RAYFARM_MAX_DEPTH": "2", "RAYFARM_MAX_SAMPLES": "300", "RAYFARM_MAX_LIVE_JOBS": "5",
           "RAYFARM_HEADER_TIMEOUT_S": "1.5", "RAYFARM_BODY_TIMEOUT_S": "2.5"}  # fmt: skip
    s = Settings.from_env(env)
    assert (s.max_pixels, s.max_tiles, s.max_spp, s.max_depth, s.max_samples, s.max_live_jobs,
            s.header_timeout_s, s.body_timeout_s) == (100, 7, 3, 2, 300, 5, 1.5, 2.5)  # fmt: skip


# -- finding 9: query bounds, messages, the documented 422 -------------------------------------
@pytest.mark.parametrize(
    ("method", "path", "params", "loc"),
    [
        ("GET", "/jobs", {"offset": 2**63}, "query.offset"),
        ("GET", "/jobs", {"offset": 2**31 + 1}, "query.offset"),
        ("GET", "/jobs", {"offset": "9" * 5000}, "query.offset"),
        ("GET", "/jobs", {"limit": 10**30}, "query.limit"),
        ("POST", "/jobs", {"tile_size": 2**64}, "query.tile_size"),
        ("POST", "/jobs", {"priority": -(2**63)}, "query.priority"),
    ],
)
def test_out_of_range_query_values_are_422(api, method, path, params, loc):
    r = api.request(method, path, params=params, json=doc())
    assert r.status_code == 422, r.text
    assert r.json()["errors"][0]["loc"] == loc


def test_a_huge_form_integer_is_422(api):
    r = api.post("/jobs", files={"scene": ("s.json", json.dumps(doc()).encode())},
                 data={"tile_size": "9" * 5000})  # fmt: skip
    assert r.status_code == 422
    assert r.json()["errors"][0]["loc"] == "tile_size"


def test_errors_never_show_the_server_temp_folder(api):
    d = doc()
    d["objects"].append({"type": "mesh", "path": "meshes/a.obj", "material": "red"})
    for data in (b"garbage", b"v 1 2\nf 1 2 3\n"):
        r = api.post("/jobs", files={"scene": ("s.json", json.dumps(d).encode()),
                                     "assets": ("meshes/a.obj", data)})  # fmt: skip
        assert r.status_code == 422, r.text
        assert tempfile.gettempdir() not in r.text and "rayfarm-upload" not in r.text, r.text
        assert "meshes/a.obj" in r.json()["errors"][0]["msg"]


def test_the_documented_422_is_the_body_sent(api, server):
    schema = httpx.get(server.url + "/openapi.json").json()
    assert "HTTPValidationError" not in schema["components"]["schemas"]
    refs = [op["responses"]["422"]["content"]["application/json"]["schema"]["$ref"]
            for ops in schema["paths"].values() for op in ops.values()
            if "422" in op["responses"]]  # fmt: skip
    assert len(refs) >= 8 and set(refs) == {"#/components/schemas/ErrorBody"}
    body = api.get("/jobs", params={"limit": 0}).json()
    error_body = schema["components"]["schemas"]["ErrorBody"]
    assert set(error_body["required"]) <= set(body) and isinstance(body["detail"], str)
    assert body["errors"] == [{"loc": "query.limit", "msg": body["errors"][0]["msg"]}]


BOMB = ('l0: &l0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]\n'
        + "".join(f"l{i}: &l{i} [{','.join([f'*l{i - 1}'] * 9)}]\n" for i in range(1, 9))
        + "lights: *l8\n").encode()  # fmt: skip


@pytest.mark.parametrize(
    ("body", "ctype", "loc", "words"),
    [
        (BOMB, "application/yaml", "document", "anchors and aliases"),
        (b"[" * 100_000 + b"]" * 100_000, "application/json", "document", "nested more than"),
        (json.dumps(doc()).replace('"width": 16', '"width": ' + "9" * 5000).encode(),
         "application/yaml", "image.width", "an integer of 5000 digits"),
    ],
)  # fmt: skip
def test_documents_that_cost_more_than_their_size_are_422(api, redis_client, body, ctype, loc,
                                                           words):  # fmt: skip
    """The audit's alias bomb cost the API 11 s and 766 MB; JSON 10^5 deep and 5,000-digit
    integers were 500s."""
    r = api.post("/jobs", content=body, headers={"Content-Type": ctype})
    assert r.status_code == 422, r.text[:300]
    assert r.json()["errors"][0]["loc"] == loc and words in r.json()["errors"][0]["msg"]
    assert redis_client.keys("rf:*") == []  # nothing stored (but the token of the request)


# -- finding 9: slow clients -------------------------------------------------------------------
def _read_all(sock: socket.socket) -> bytes:
    out = b""
    while chunk := sock.recv(65536):
        out += chunk
    return out


def test_a_half_sent_body_is_a_408(server):
    """A POST that declares 1,000 bytes and sends 10 was held for ever."""
    auth = f"Authorization: Bearer {server.admin_token()}\r\n".encode()
    with socket.create_connection(("127.0.0.1", server.port), timeout=30) as sock:
        sock.sendall(b"POST /api/v1/jobs HTTP/1.1\r\nHost: x\r\nContent-Type: application/json"
                     b"\r\n" + auth + b"Content-Length: 1000\r\n\r\n" + b'{"format":')  # fmt: skip
        answer = _read_all(sock)
    head, _, body = answer.partition(b"\r\n\r\n")
    assert head.startswith(b"HTTP/1.1 408"), answer[:300]
    assert json.loads(body)["errors"] == [
        {"loc": "body", "msg": f"no part of the body came for {BODY_TIMEOUT_S:g} s"}
    ]
    assert httpx.get(server.url + "/healthz").status_code == 200


def test_rayfarm_serve_closes_a_connection_whose_head_never_ends(redis_server, tmp_path):
    """`rayfarm serve` (uvicorn) waited for ever for a request head: 2,000 slow connections were
    held. Now a head must be complete within header_timeout_s; a quick client is unaffected."""
    port = free_port()
    env = {**os.environ, "REDIS_URL": redis_server.url, "RAYFARM_DATA": str(tmp_path),
           "RAYFARM_HEADER_TIMEOUT_S": "0.5", "RAYFARM_ASSEMBLER": "0"}  # fmt: skip
    proc = subprocess.Popen([sys.executable, "-m", "service.cli", "serve", "--port", str(port)],
                            env=env)  # fmt: skip
    try:
        url = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 30
        while True:
            try:
                if httpx.get(url + "/healthz", timeout=1).status_code == 200:
                    break
            except httpx.TransportError:
                assert time.monotonic() < deadline, "rayfarm serve did not start"
                time.sleep(0.1)
        with socket.create_connection(("127.0.0.1", port), timeout=30) as idle, \
                socket.create_connection(("127.0.0.1", port), timeout=30) as slow:  # fmt: skip
            slow.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n")  # and never the blank line
            assert _read_all(slow) == b""  # closed by the server, not by our 30 s timeout
            assert _read_all(idle) == b""
        with socket.create_connection(("127.0.0.1", port), timeout=30) as big:
            big.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\nX-Big: " + b"a" * 70_000)
            answer = _read_all(big)  # a head past 64 KiB: a 400 in the JSON error shape
        head, _, body = answer.partition(b"\r\n\r\n")
        assert head.startswith(b"HTTP/1.1 400") and b"application/json" in head, answer[:300]
        assert json.loads(body)["errors"][0]["loc"] == "request"
        with httpx.Client(base_url=url) as client:  # keep-alive requests in a row still work
            assert [client.get("/healthz").status_code for _ in range(3)] == [200] * 3
    finally:
        proc.terminate()
        proc.wait(30)
