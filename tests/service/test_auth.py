"""Authentication and isolation (issue 12, finding 3; farm-api.md "Authentication and
isolation"): tokens, roles, 404 across users, the dashboard's session cookie, and the cross-site
check. The real API (uvicorn) on the private Redis; every request is a real HTTP request.

Finding 3 was: no authentication at all, so anyone who reached the API could list, download,
cancel or delete every job, and any web page could submit jobs cross-site.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import re
import subprocess
import sys
import time

import httpx
import pytest
from farm_harness import ApiServer

from scenes import feature_scene
from service.settings import Settings
from service.tokens import Role, TokenStore

OPEN = {("GET", "/api/v1/healthz"), ("POST", "/api/v1/session")}  # no token needed
EVIL = "http://evil.example"


@pytest.fixture(scope="module")
def server(redis_server, tmp_path_factory):
    settings = Settings(redis_url=redis_server.url, data_dir=tmp_path_factory.mktemp("data"),
                        assembler=False, max_live_jobs=2, max_farm_jobs=3)  # fmt: skip
    api = ApiServer(settings).start()
    yield api
    api.stop()


@pytest.fixture
def admin(server, redis_client):
    with server.client("/api/v1") as client:
        yield client


@pytest.fixture
def users(server, admin):
    """alice and bob: two user tokens, as clients."""
    clients = {n: server.client("/api/v1", token=server.user_token(n)) for n in ("alice", "bob")}
    yield clients
    for c in clients.values():
        c.close()


def job_of(client: httpx.Client, **image) -> dict:
    r = client.post("/jobs", json=feature_scene(8, 8) | ({"image": image} if image else {}))
    assert r.status_code == 201, r.text
    return r.json()


def operations(server: ApiServer) -> list[tuple[str, str]]:
    """Every (method, path) of the OpenAPI document under /api/v1 and at the root (metrics),
    path parameters filled with well-formed ids."""
    schema = httpx.get(server.url + "/openapi.json").json()
    out = []
    for path, ops in schema["paths"].items():
        for method in ops:
            filled = path.replace("{job_id}", "0123456789ab").replace("{name}", "someone")
            out.append((method.upper(), filled))
    return out


# -- tokens --------------------------------------------------------------------------------------
def test_every_endpoint_but_healthz_needs_a_token(server, admin, redis_client):
    """No token, a malformed header, an unknown token and a revoked one: 401 with
    WWW-Authenticate: Bearer, on every operation the API documents (so a new one is covered)."""
    revoked = server.user_token("gone")
    assert admin.delete("/tokens/gone").status_code == 204
    headers = [{}, {"Authorization": "Basic YWxhZGRpbjpvcGVuc2VzYW1l"},
               {"Authorization": "Bearer"}, {"Authorization": "Bearer rf_" + "x" * 43},
               {"Authorization": f"Bearer {revoked}"}]  # fmt: skip
    ops = operations(server)
    assert len(ops) >= 15
    for method, path in ops:
        if (method, path) in OPEN or path in ("/healthz",):
            continue
        for h in headers:
            r = httpx.request(method, server.url + path, headers=h, timeout=30)
            assert r.status_code == 401, (method, path, h, r.status_code, r.text)
            assert r.headers["www-authenticate"].startswith("Bearer"), (method, path)
            assert r.json()["errors"][0]["loc"] == "header.Authorization"
    assert httpx.get(server.url + "/healthz").status_code == 200
    assert redis_client.keys("rf:*") == []  # nothing was stored by any of them


def test_tokens_are_random_shown_once_and_stored_only_as_hashes(server, admin, redis_client):
    r = admin.post("/tokens", json={"name": "carol", "role": "user"})
    assert r.status_code == 201 and set(r.json()) == {"name", "role", "token"}
    token = r.json()["token"]
    assert re.fullmatch(r"rf_[A-Za-z0-9_-]{43}", token)  # 32 random bytes: 256 bits
    sha = hashlib.sha256(token.encode()).hexdigest()
    dumped = b"".join(k + (redis_client.dump(k) or b"") for k in redis_client.keys("*"))
    assert token.encode() not in dumped and token[3:20].encode() not in dumped
    assert redis_client.hget("rfauth:tokens", "carol") == sha.encode()
    listed = admin.get("/tokens").json()
    assert {t["name"] for t in listed} == {"admin", "carol"}
    assert all(set(t) == {"name", "role", "created_at", "last_used"} for t in listed)
    assert token not in json.dumps(listed) and sha not in json.dumps(listed)
    again = admin.post("/tokens", json={"name": "carol"})
    assert again.status_code == 409 and again.json()["errors"][0]["loc"] == "body.name"
    for bad in ("", "a b", "../x", "x" * 65, "café", "a:b"):
        assert admin.post("/tokens", json={"name": bad}).status_code == 422, bad
    assert admin.post("/tokens", json={"name": "x", "role": "root"}).status_code == 422


def test_a_token_is_compared_in_constant_time(server, redis_client, monkeypatch):
    """The presented token's sha256 is compared with the stored one by hmac.compare_digest
    (a plain == would stop at the first differing character)."""
    store = TokenStore(redis_client)
    token = store.create("dave", Role.USER)
    calls = []
    real = hmac.compare_digest

    def spy(a, b):
        calls.append((a, b))
        return real(a, b)

    monkeypatch.setattr("service.tokens.hmac.compare_digest", spy)
    assert store.lookup(token).name == "dave"
    sha = hashlib.sha256(token.encode()).hexdigest()
    assert calls == [(sha, sha)]
    assert store.lookup(token[:-1] + ("A" if token[-1] != "A" else "B")) is None


def test_revoking_a_token_takes_effect_at_once(server, admin, users):
    alice = users["alice"]
    job = job_of(alice)
    assert alice.get(f"/jobs/{job['id']}").status_code == 200
    assert admin.delete("/tokens/alice").status_code == 204
    assert alice.get(f"/jobs/{job['id']}").status_code == 401
    assert admin.delete("/tokens/alice").status_code == 404
    assert admin.delete("/tokens/no:such").status_code == 404
    assert admin.get(f"/jobs/{job['id']}").json()["owner"] == "alice"  # the job stays


def test_last_used_is_recorded(server, admin, users):
    before = {t["name"]: t for t in admin.get("/tokens").json()}
    assert before["bob"]["last_used"] is None
    users["bob"].get("/jobs")
    after = {t["name"]: t for t in admin.get("/tokens").json()}
    assert after["bob"]["last_used"] is not None


# -- isolation -----------------------------------------------------------------------------------
def test_a_user_sees_and_acts_on_its_own_jobs_only(server, admin, users):
    """Another user's job answers 404, exactly as a job that does not exist, on every job
    route; listings and the farm's event stream show a user its own jobs only."""
    alice, bob = users["alice"], users["bob"]
    mine = job_of(alice)
    jid = mine["id"]
    assert mine["owner"] == "alice"
    routes = [("GET", ""), ("GET", "/image"), ("GET", "/preview.png"), ("GET", "/events"),
              ("GET", "/tiles"), ("POST", "/cancel"), ("DELETE", "")]  # fmt: skip
    for method, tail in routes:
        theirs = bob.request(method, f"/jobs/{jid}{tail}")
        none = bob.request(method, f"/jobs/0123456789ab{tail}")
        assert theirs.status_code == none.status_code == 404, (method, tail)
        assert theirs.json()["errors"] == none.json()["errors"]
    assert bob.get("/jobs").json() == []
    assert [j["id"] for j in alice.get("/jobs").json()] == [jid]
    theirs = job_of(bob)
    assert {j["id"] for j in admin.get("/jobs").json()} == {jid, theirs["id"]}
    assert admin.get(f"/jobs/{jid}").status_code == 200  # an admin sees every job
    assert alice.get(f"/jobs/{jid}").json()["status"] == "queued"  # bob's cancel did nothing
    assert alice.post(f"/jobs/{jid}/cancel").status_code == 200
    assert alice.delete(f"/jobs/{jid}").status_code == 204


def test_the_farm_event_stream_shows_a_user_its_own_jobs(server, admin, users):
    alice, bob = users["alice"], users["bob"]
    since = "0-0"
    a = job_of(alice)["id"]
    b = job_of(bob)["id"]
    alice.post(f"/jobs/{a}/cancel")
    bob.post(f"/jobs/{b}/cancel")

    def seen(client: httpx.Client, n: int) -> list[str]:
        jobs = []
        with client.stream("GET", "/events", params={"last_event_id": since}) as r:
            assert r.status_code == 200
            for line in r.iter_lines():
                if line.startswith("data:"):
                    jobs.append(json.loads(line[5:])["job"])
                    if len(jobs) == n:
                        return jobs
        return jobs

    assert seen(alice, 2) == [a, a]  # queued, cancelled: bob's two events left out
    assert seen(bob, 2) == [b, b]
    assert seen(admin, 4) == [a, b, a, b]


def test_roles_user_cannot_see_workers_or_tokens(server, admin, users):
    bob = users["bob"]
    for method, path in (("GET", "/workers"), ("GET", "/tokens"), ("DELETE", "/tokens/alice")):
        r = bob.request(method, path)
        assert r.status_code == 403, (method, path)
        assert "admin" in r.json()["detail"]
    r = bob.post("/tokens", json={"name": "mallory", "role": "admin"})
    assert r.status_code == 403
    assert admin.get("/workers").status_code == 200
    assert bob.get("/limits").status_code == 200 and bob.get("/session").json() == {
        "name": "bob", "role": "user"}  # fmt: skip
    assert httpx.get(server.url + "/metrics", headers=bob.headers).status_code == 200


def test_live_jobs_are_limited_per_user_and_for_the_farm(server, admin, users):
    """max_live_jobs = 2 per token name, max_farm_jobs = 3 for all: a 422 naming the limit."""
    alice, bob = users["alice"], users["bob"]
    first = [job_of(alice) for _ in range(2)]
    r = alice.post("/jobs", json=feature_scene(8, 8))
    assert r.status_code == 422 and (r.json()["limit"], r.json()["value"]) == ("max_live_jobs", 2)
    job_of(bob)  # bob is not held back by alice's jobs
    r = bob.post("/jobs", json=feature_scene(8, 8))
    assert r.status_code == 422 and r.json()["limit"] == "max_farm_jobs"
    alice.post(f"/jobs/{first[0]['id']}/cancel")
    job_of(alice)  # a cancelled job is not live: room again


# -- configured admin token ------------------------------------------------------------------------
def test_the_configured_admin_token_is_registered_and_rotated(redis_server, redis_client,
                                                              tmp_path):  # fmt: skip
    """RAYFARM_ADMIN_TOKEN (Settings.admin_token) becomes the token named admin; a restart
    with another value rotates it: the old one is refused."""
    old, new = "o" * 40, "n" * 40
    for token, stale in ((old, None), (new, old)):
        settings = Settings(redis_url=redis_server.url, data_dir=tmp_path, assembler=False,
                            admin_token=token)  # fmt: skip
        api = ApiServer(settings).start()
        try:
            url = api.url + "/api/v1/tokens"
            deadline = time.monotonic() + 10  # registered by the API's start-up task
            while httpx.get(url, headers={"Authorization": f"Bearer {token}"}).status_code != 200:
                assert time.monotonic() < deadline
                time.sleep(0.05)
            if stale:
                assert httpx.get(url, headers={"Authorization": f"Bearer {stale}"}).status_code \
                    == 401  # fmt: skip
        finally:
            api.stop()
    with pytest.raises(ValueError, match="at least 32"):
        Settings(admin_token="short")


# -- the dashboard's session, and cross-site requests ----------------------------------------------
def test_the_session_cookie_is_httponly_samesite_strict(server, admin, users):
    with httpx.Client(base_url=server.url + "/api/v1") as browser:
        assert browser.post("/session", json={"token": "rf_" + "z" * 43}).status_code == 401
        r = browser.post("/session", json={"token": server.user_token("alice")})
        assert r.status_code == 200 and r.json() == {"name": "alice", "role": "user"}
        cookie = r.headers["set-cookie"]
        assert cookie.startswith("rf_session=")
        for attr in ("HttpOnly", "SameSite=strict", "Path=/"):
            assert attr.lower() in cookie.lower(), cookie
        assert browser.get("/session").json()["name"] == "alice"
        assert browser.get("/jobs").status_code == 200
        assert browser.delete("/session", headers={"Origin": server.url}).status_code == 204
        assert browser.get("/jobs").status_code == 401  # signed out: the session is gone


def test_a_session_ends_with_its_token(server, admin):
    with httpx.Client(base_url=server.url + "/api/v1") as browser:
        browser.post("/session", json={"token": server.user_token("erin")})
        assert browser.get("/jobs").status_code == 200
        admin.delete("/tokens/erin")
        assert browser.get("/jobs").status_code == 401


def test_no_state_change_across_sites(server, admin, redis_client):
    """A page on another site cannot change anything: a state-changing request whose Origin is
    not this server is a 403 whatever its credentials; with the session cookie it must also
    show that it is same-origin (Origin, Sec-Fetch-Site or Referer). Nothing is stored."""
    doc = feature_scene(8, 8)
    r = admin.post("/jobs", json=doc, headers={"Origin": EVIL})
    assert r.status_code == 403 and r.json()["errors"][0]["loc"] == "header.Origin"
    assert admin.post("/jobs", json=doc, headers={"Origin": "null"}).status_code == 403
    with httpx.Client(base_url=server.url + "/api/v1") as browser:
        browser.post("/session", json={"token": server.admin_token()})
        for headers in ({}, {"Origin": EVIL}, {"Sec-Fetch-Site": "cross-site"},
                        {"Sec-Fetch-Site": "same-site"}, {"Referer": EVIL + "/page"},
                        {"Origin": server.url.replace("127.0.0.1", "localhost")}):  # fmt: skip
            r = browser.post("/jobs", json=doc, headers=headers)
            assert r.status_code == 403, (headers, r.text)
        assert redis_client.keys("rf:*") == []
        for same in ({"Origin": server.url}, {"Sec-Fetch-Site": "same-origin"},
                     {"Referer": server.url + "/#job/x"}):  # fmt: skip
            r = browser.post("/jobs", json=doc, headers=same)
            assert r.status_code == 201, same
            cancel = browser.post(f"/jobs/{r.json()['id']}/cancel", headers=same)
            assert cancel.status_code == 200  # (max_live_jobs is 2 here)
        # reading is not a state change: a GET with the cookie needs no Origin
        assert browser.get("/jobs").status_code == 200


# -- the token CLI -------------------------------------------------------------------------------
def test_the_token_cli_creates_lists_and_revokes(server, admin, tmp_path):
    def rayfarm(*args: str, token: str | None = None) -> subprocess.CompletedProcess:
        """The CLI in an empty folder (no ./rayfarm-data/admin.token), the token in the env."""
        env = {"PATH": "/usr/bin:/bin"} | ({"RAYFARM_TOKEN": token} if token else {})
        return subprocess.run([sys.executable, "-m", "service.cli", *args], env=env,
                              cwd=tmp_path, capture_output=True, text=True, timeout=60)  # fmt: skip

    s = ["--server", server.url]
    made = rayfarm("token", "create", "frank", *s, "--token", server.admin_token())
    assert made.returncode == 0, made.stderr
    token = made.stdout.strip()
    assert re.fullmatch(r"rf_[A-Za-z0-9_-]{43}", token) and "shown this once" in made.stderr
    whoami = {"Authorization": f"Bearer {token}"}
    assert httpx.get(server.url + "/api/v1/session", headers=whoami).json()["role"] == "user"
    boss = rayfarm("token", "create", "grace", "--admin", *s, token=server.admin_token())
    assert boss.returncode == 0
    listed = rayfarm("token", "list", *s, token=boss.stdout.strip())
    assert listed.returncode == 0
    rows = {line.split()[0]: line.split()[1] for line in listed.stdout.splitlines()[1:]}
    assert rows == {"admin": "admin", "frank": "user", "grace": "admin"}
    assert token not in listed.stdout
    denied = rayfarm("token", "list", *s, token=token)  # a user's token
    assert denied.returncode == 1 and "403" in denied.stderr and "admin" in denied.stderr
    assert rayfarm("token", "revoke", "frank", *s, token=server.admin_token()).returncode == 0
    assert httpx.get(server.url + "/api/v1/session",
                     headers={"Authorization": f"Bearer {token}"}).status_code == 401  # fmt: skip
    none = rayfarm("token", "list", *s)
    assert none.returncode == 1 and "401" in none.stderr and "--token" in none.stderr
