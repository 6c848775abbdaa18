"""Issue 12, finding 7: `rayfarm up` supervises its processes. A worker killed with -9 is
replaced, a Redis killed with -9 is restarted with its data (AOF), SIGTERM stops every child,
and even a SIGKILLed `up` leaves none behind (PR_SET_PDEATHSIG). Real processes, real ports."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from scenes import feature_scene
from worker.redis_server import free_port

RAYFARM = [sys.executable, "-m", "service.cli"]
# up must start its own Redis; no token but the one up makes
UNSET = ("REDIS_URL", "RAYFARM_TOKEN", "RAYFARM_TOKEN_FILE", "RAYFARM_ADMIN_TOKEN")
ENV = {k: v for k, v in os.environ.items() if k not in UNSET}
SCENE = json.dumps(feature_scene(32, 24))


def gone(pid: int) -> bool:
    try:
        return "zombie" in Path(f"/proc/{pid}/status").read_text().lower()
    except FileNotFoundError:
        return True


def wait(predicate, timeout: float, what: str, log=lambda: ""):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            value = predicate()
            if value:
                return value
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise AssertionError(f"timed out after {timeout:g} s waiting for {what}\n{log()}")


class Up:
    """A `rayfarm up` subprocess, its output in a log file."""

    def __init__(self, tmp_path: Path, workers: int = 2):
        self.port = free_port()
        self.base = f"http://127.0.0.1:{self.port}/api/v1"
        self.log_path = tmp_path / "up.log"
        with open(self.log_path, "wb") as log:
            self.proc = subprocess.Popen(
                [*RAYFARM, "up", "--workers", str(workers), "--port", str(self.port), "--data",
                 str(tmp_path / "farm"), "--lease-ms", "2000"],
                env=ENV, stdout=log, stderr=subprocess.STDOUT,
            )  # fmt: skip
        wait(self.healthy, 60, "rayfarm up", self.log)
        token = (tmp_path / "farm" / "admin.token").read_text().strip()
        self.auth = {"Authorization": f"Bearer {token}"}

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def healthy(self) -> bool:
        assert self.proc.poll() is None, f"rayfarm up exited:\n{self.log()}"
        return httpx.get(f"{self.base}/healthz", timeout=2).status_code == 200

    def children(self) -> dict[int, str]:
        """pid → "redis" or "worker", the live children of `up`."""
        out = subprocess.run(["pgrep", "-P", str(self.proc.pid)], capture_output=True,
                             text=True).stdout  # fmt: skip
        kids = {}
        for pid in map(int, out.split()):
            try:
                cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
            except FileNotFoundError:
                continue
            if not gone(pid):
                kids[pid] = "redis" if b"redis-server" in cmd else "worker"
        return kids

    def of(self, kind: str) -> list[int]:
        return [p for p, k in self.children().items() if k == kind]

    def render(self) -> str:
        """Submit the scene and wait until its job is done; returns the job id."""
        files = {"scene": ("scene.json", SCENE, "application/json")}
        r = httpx.post(
            f"{self.base}/jobs", files=files, data={"tile_size": "8"}, timeout=30, headers=self.auth
        )
        assert r.status_code == 201, r.text
        job = r.json()["id"]
        wait(lambda: self.job(job)["status"] == "done", 60, f"job {job} done", self.log)
        return job

    def job(self, job: str) -> dict:
        return httpx.get(f"{self.base}/jobs/{job}", timeout=10, headers=self.auth).json()

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(60)
            except subprocess.TimeoutExpired:
                self.proc.kill()


@pytest.mark.slow
def test_up_respawns_a_dead_worker_and_restarts_a_dead_redis(tmp_path):
    """kill -9 of a worker: another takes its place and a job completes; kill -9 of Redis: it is
    restarted with its data (the done job is still there) and the next job completes; SIGTERM
    to `up` stops every child."""
    up = Up(tmp_path)
    try:
        workers = wait(lambda: len(up.of("worker")) == 2 and up.of("worker"), 30, "2 workers")
        os.kill(workers[0], signal.SIGKILL)
        wait(lambda: len(set(up.of("worker")) - set(workers)) == 1 and len(up.of("worker")) == 2,
             30, "a new worker", up.log)  # fmt: skip
        assert "exited (-9); starting another" in up.log()
        first = up.render()

        (redis_pid,) = up.of("redis")
        os.kill(redis_pid, signal.SIGKILL)
        wait(lambda: up.of("redis") and up.of("redis") != [redis_pid], 30, "Redis again", up.log)
        wait(up.healthy, 30, "the API healthy again", up.log)
        assert up.job(first)["status"] == "done"  # kept: the AOF
        up.render()
        kids = up.children()
        assert sorted(kids.values()) == ["redis", "worker", "worker"], kids
    finally:
        up.stop()
    assert up.proc.returncode == 0, up.log()
    wait(lambda: all(gone(p) for p in kids), 30, f"every child of up gone: {kids}")


@pytest.mark.slow
def test_a_killed_up_leaves_no_orphans(tmp_path):
    """SIGKILL to `up` (no cleanup of its own can run): its Redis and workers still go."""
    up = Up(tmp_path)
    try:
        kids = wait(lambda: len(up.children()) == 3 and up.children(), 30, "Redis, 2 workers")
    finally:
        up.proc.kill()
        up.proc.wait()
    wait(lambda: all(gone(p) for p in kids), 60, f"the orphans {kids} to exit")
