"""deploy/healthcheck.py against the session's real Redis and a real worker process; and
docs/deploy.md names only what exists."""

from __future__ import annotations

import http.server
import re
import signal
import socket
import sys
import threading
import time

import pytest
from deploy_files import (
    DEPLOY,
    ROOT,
    healthcheck,
)

# == deploy/healthcheck.py =======================================================================


@pytest.mark.slow
def test_healthcheck_worker_heartbeat(redis_server, redis_client, tmp_path):
    from worker.queue import Queue

    q = Queue(redis_client)
    url = redis_server.url
    state = ["--state-dir", str(tmp_path)]
    rc, out = healthcheck("worker", "--name", "w-1", *state, url=url)
    assert rc == 1 and "no heartbeat" in out, out
    q.heartbeat("w-1", {"current": "", "tiles_done": 0}, ttl_s=30)
    rc, out = healthcheck("worker", *state, url=url, RAYFARM_WORKER_NAME="w-1")
    assert rc == 0 and "w-1 alive" in out, out
    assert healthcheck("worker", "--ready", "--name", "w-1", *state, url=url)[0] == 0
    # a short TTL that runs out: the worker is dead as far as the farm knows (the alive checks
    # above have a long one: each check is a Python start-up, 0.3 s or more on a loaded machine)
    q.heartbeat("w-1", {"current": "", "tiles_done": 0}, ttl_s=0.3)
    time.sleep(0.5)
    assert healthcheck("worker", "--name", "w-1", *state, url=url)[0] == 1
    # no name: the worker's default id is <hostname>-<pid>
    q.heartbeat(f"{socket.gethostname()}-4242", {"current": ""}, ttl_s=30)
    rc, out = healthcheck("worker", *state, url=url)
    assert rc == 0 and f"{socket.gethostname()}-4242" in out, out


def test_healthcheck_worker_redis_down(tmp_path):
    dead = "redis://127.0.0.1:9/0"  # the discard port: nothing listens
    rc, out = healthcheck("worker", "--name", "w", url=dead)
    assert rc == 0 and "Redis unreachable" in out, out  # liveness: not the worker's fault
    rc, out = healthcheck("worker", "--ready", "--name", "w", url=dead)
    assert rc == 1 and "Redis unreachable" in out, out


def test_healthcheck_stuck_tile(redis_server, redis_client, tmp_path):
    from worker.queue import Queue

    q = Queue(redis_client)
    args = ["worker", "--name", "w-2", "--max-tile-s", "0.5", "--state-dir", str(tmp_path)]
    q.heartbeat("w-2", {"current": "job:3", "tiles_done": 7}, ttl_s=30)
    assert healthcheck(*args, url=redis_server.url)[0] == 0  # first sight of tile 3
    time.sleep(0.7)
    rc, out = healthcheck(*args, url=redis_server.url)
    assert rc == 1 and "on tile job:3" in out, out
    q.heartbeat("w-2", {"current": "job:4", "tiles_done": 8}, ttl_s=30)  # it moved on
    assert healthcheck(*args, url=redis_server.url)[0] == 0


@pytest.mark.slow
def test_healthcheck_real_worker(redis_server, redis_client, tmp_path):
    """A real `rayfarm worker`: healthy while it runs, unhealthy once stopped past its TTL."""
    from farm_harness import Workers

    from worker.queue import Queue

    with Workers(redis_server.url, tmp_path / "logs", heartbeat_s=0.3) as farm:
        (proc,) = farm.start(1)
        farm.wait_ready(Queue(redis_client))
        rc, out = healthcheck("worker", "--name", proc.consumer, url=redis_server.url)
        assert rc == 0, out
        proc.signal(signal.SIGSTOP)
        try:
            time.sleep(1.2)  # TTL = 3 heartbeats = 0.9 s
            rc, out = healthcheck("worker", "--name", proc.consumer, url=redis_server.url)
            assert rc == 1 and "no heartbeat" in out, out
        finally:
            proc.signal(signal.SIGCONT)


class _Health(http.server.BaseHTTPRequestHandler):
    status = 200

    def do_GET(self):  # noqa: N802
        self.send_response(type(self).status)
        self.end_headers()

    def log_message(self, *args):
        pass


def test_healthcheck_api():
    server = http.server.HTTPServer(("127.0.0.1", 0), _Health)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    url = f"http://127.0.0.1:{server.server_port}/healthz"
    try:
        assert healthcheck("api", "--url", url, url="")[0] == 0
        _Health.status = 503  # Redis down: the API lives, but is not ready
        assert healthcheck("api", "--url", url, url="")[0] == 0
        assert healthcheck("api", "--ready", "--url", url, url="")[0] == 1
        _Health.status = 500
        assert healthcheck("api", "--url", url, url="")[0] == 1
    finally:
        server.shutdown()
        server.server_close()
        _Health.status = 200
    assert healthcheck("api", "--url", url, url="")[0] == 1  # nothing listens any more


def test_healthcheck_role_from_pid1(tmp_path):
    sys.path.insert(0, str(DEPLOY))
    try:
        import healthcheck as hc
    finally:
        sys.path.remove(str(DEPLOY))
    cmdline = tmp_path / "cmdline"
    for argv, want in (
        (["/sbin/docker-init", "--", "/opt/venv/bin/rayfarm", "worker"], ("worker", 8000)),
        (
            [
                "/opt/venv/bin/python",
                "/opt/venv/bin/rayfarm",
                "serve",
                "--host",
                "0.0.0.0",
                "--port",
                "8123",
            ],
            ("api", 8123),
        ),  # fmt: skip
        (["sh"], (None, 8000)),
    ):
        cmdline.write_bytes(("\0".join(argv) + "\0").encode())
        assert hc.role_from_pid1(cmdline) == want


# == docs/deploy.md ==============================================================================
def test_deploy_doc_names_what_exists():
    doc = (ROOT / "docs" / "deploy.md").read_text()
    for path in sorted(set(re.findall(r"`((?:deploy|tests|bench)/[\w./-]+\.\w+)`", doc))):
        assert (ROOT / path).exists(), f"docs/deploy.md names {path}, which does not exist"
    for needed in (
        "rayfarm up",
        "docker compose up",
        "--scale worker=",
        "kubectl apply -k",
        "create secret generic rayfarm-redis",
        "--from-literal=worker-password=",
        "create secret generic rayfarm-api",
        "create secret generic rayfarm-keda",
        "RAYFARM_WORKER_PASSWORD",
        "RAYFARM_ADMIN_TOKEN",
        "rayfarm token create keda",
        "rayfarm token revoke NAME",
        "### Rotating the workers' Redis password",
        "ACL SETUSER rayfarm-worker on '>NEW'",
        "ACL SETUSER rayfarm-worker '<OLD'",
        "### Rotating the admin token",
        "authMode: bearer",
        "rayfarm_queue_depth",
        "appendfsync",
    ):
        assert needed in doc, needed
