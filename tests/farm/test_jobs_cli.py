"""`rayfarm jobs` against a real `rayfarm up` (farm-api.md "Operating jobs", issue 14): list,
show, pause, resume, priority, retry, cancel and rm, each a real CLI process talking to the real
API, the farm's workers rendering; images bit-identical to a local render."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from scenes import feature_scene
from tracer.imageio import read_image
from tracer.loading import load_scene
from tracer.render import render_image
from tracer.world import World
from worker.queue import Queue
from worker.redis_server import free_port

RAYFARM = [sys.executable, "-m", "service.cli"]
TILE = 8


def slow_doc(spp: int = 512) -> dict:
    """128 x 96 at spp 512: about 4 s on one worker, 192 tiles of 8 pixels."""
    doc = feature_scene(128, 96)
    doc["image"]["spp"] = spp
    return doc


@pytest.fixture
def up(redis_server, redis_client, tmp_path):
    """rayfarm up --workers 1 on the session's Redis (REDIS_URL), its admin token in the
    environment of the CLI calls."""
    port = free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("RAYFARM_")}
    env["REDIS_URL"] = redis_server.url
    log = open(tmp_path / "up.log", "wb")  # noqa: SIM115 (closed below)
    proc = subprocess.Popen([*RAYFARM, "up", "--workers", "1", "--port", str(port), "--data",
                             str(tmp_path / "farm")], env=env, stdout=log,
                            stderr=subprocess.STDOUT)  # fmt: skip
    base = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60
    while True:
        assert proc.poll() is None, (tmp_path / "up.log").read_text()
        try:
            if httpx.get(base + "/healthz", timeout=1).status_code == 200:
                break
        except httpx.HTTPError:
            pass
        assert time.monotonic() < deadline
        time.sleep(0.1)
    token = (tmp_path / "farm" / "admin.token").read_text().strip()
    cli_env = {**env, "RAYFARM_SERVER": base, "RAYFARM_TOKEN": token}
    yield base, token, cli_env
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=60)
    log.close()


def jobs(env, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*RAYFARM, "jobs", *args], env=env, capture_output=True, text=True,
                          timeout=60)  # fmt: skip


def api_job(base: str, token: str, job: str) -> dict:
    return httpx.get(f"{base}/api/v1/jobs/{job}", headers={"Authorization": f"Bearer {token}"},
                     timeout=10).json()  # fmt: skip


def wait_done(base: str, token: str, job: str, timeout: float = 90) -> dict:
    deadline = time.monotonic() + timeout
    while (rec := api_job(base, token, job))["status"] != "done":
        assert rec["status"] in ("queued", "rendering"), rec
        assert time.monotonic() < deadline, rec
        time.sleep(0.1)
    return rec


def image(base: str, token: str, job: str, tmp_path: Path) -> np.ndarray:
    r = httpx.get(f"{base}/api/v1/jobs/{job}/image", params={"format": "exr"},
                  headers={"Authorization": f"Bearer {token}"}, timeout=60)  # fmt: skip
    path = tmp_path / f"{job}.exr"
    path.write_bytes(r.content)
    return read_image(path)[0]


def submit(env, tmp_path: Path, doc: dict, name: str, priority: int = 0) -> str:
    path = tmp_path / f"{name}.json"
    path.write_text(json.dumps(doc))
    res = subprocess.run([*RAYFARM, "submit", str(path), "--tile-size", str(TILE), "--priority",
                          str(priority)], env=env, capture_output=True, text=True,
                         timeout=60)  # fmt: skip
    assert res.returncode == 0, res.stderr
    return res.stdout.split()[1]  # "job ID queued: ..."


def test_pause_priority_resume_show_and_rm(up, tmp_path):
    base, token, env = up
    doc = slow_doc()
    job = submit(env, tmp_path, doc, "slow")
    paused = jobs(env, "pause", job)
    assert paused.returncode == 0 and "paused" in paused.stdout, paused.stderr
    time.sleep(1.0)
    done_then = api_job(base, token, job)["tiles_done"]
    time.sleep(1.0)  # paused: no new tile (one running when it was paused may still land)
    assert api_job(base, token, job)["tiles_done"] == done_then < 192
    listed = jobs(env)
    assert listed.returncode == 0 and job in listed.stdout and "paused" in listed.stdout
    prio = jobs(env, "priority", job, "7")
    assert prio.returncode == 0 and api_job(base, token, job)["priority"] == 7
    assert jobs(env, "resume", job).returncode == 0
    wait_done(base, token, job)
    want = render_image(World(load_scene(doc)), TILE)
    np.testing.assert_array_equal(image(base, token, job, tmp_path), want)
    shown = jobs(env, "show", job)
    assert shown.returncode == 0
    assert json.loads(shown.stdout)["tiles_by_state"] == {"done": 192}
    assert jobs(env, "rm", job).returncode == 0
    gone = jobs(env, "show", job)
    assert gone.returncode == 1 and "404" in gone.stderr
    assert jobs(env, "priority", job).returncode == 2  # usage: N missing
    assert jobs(env, "resume", job).returncode == 1


def test_retry_a_failed_job_and_cancel(up, redis_server, tmp_path):
    base, token, env = up
    busy = slow_doc(spp=2048)
    other = submit(env, tmp_path, busy, "cancelled", priority=10)  # the worker is busy with it
    doc = feature_scene(40, 30)
    job = submit(env, tmp_path, doc, "fails")
    assert jobs(env, "pause", job).returncode == 0  # hold it while it is made to fail
    q = Queue.from_url(redis_server.url)
    q.r.zadd("rf:active", {job: 0})  # let the test's own consumer take a tile
    tile = q.take_new("faulty", [job])
    q.dead_letter(tile, "faulty", "boom")
    assert api_job(base, token, job)["status"] == "failed"
    failed = json.loads(jobs(env, "show", job).stdout)
    assert failed["failed_tiles"][0]["error"] == "boom"
    cancelled = jobs(env, "cancel", other)
    assert cancelled.returncode == 0 and "cancelled" in cancelled.stdout
    again = jobs(env, "cancel", other)
    assert again.returncode == 1 and "409" in again.stderr
    retried = jobs(env, "retry", job)
    assert retried.returncode == 0, retried.stderr
    wait_done(base, token, job)
    np.testing.assert_array_equal(image(base, token, job, tmp_path),
                                  render_image(World(load_scene(doc)), TILE))  # fmt: skip


def test_submit_progressive_wait_and_finish(up, tmp_path):
    """`rayfarm submit --progressive --wait -o`: the image of the last pass, bit-identical to a
    local render; `rayfarm jobs finish` ends a progressive job after its current pass, and is
    refused (409) for a plain one."""
    base, token, env = up
    doc = feature_scene(64, 48)
    doc["image"]["adaptive"] = {"min_spp": 4, "max_spp": 16, "threshold": 0.02}
    path = tmp_path / "prog.json"
    path.write_text(json.dumps(doc))
    out = tmp_path / "prog.exr"
    res = subprocess.run([*RAYFARM, "submit", str(path), "--progressive", "--tile-size",
                          str(TILE), "-o", str(out)], env=env, capture_output=True, text=True,
                         timeout=120)  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "4 passes" in res.stdout  # sample 0, the rest of the first pass, 8 and 16 spp
    np.testing.assert_array_equal(read_image(out)[0], render_image(World(load_scene(doc)), TILE))
    plain = submit(env, tmp_path, feature_scene(16, 16), "plain")
    wait_done(base, token, plain)
    refused = jobs(env, "finish", plain)
    assert refused.returncode == 1 and "409" in refused.stderr
    slow = feature_scene(128, 96)  # threshold 0: every pixel to 256 spp, 8 passes
    slow["image"]["adaptive"] = {"min_spp": 4, "max_spp": 256, "threshold": 0.0}
    path.write_text(json.dumps(slow))
    res = subprocess.run([*RAYFARM, "submit", str(path), "--progressive", "--tile-size",
                          str(TILE)], env=env, capture_output=True, text=True,
                         timeout=60)  # fmt: skip
    job = res.stdout.split()[1]
    deadline = time.monotonic() + 60
    while api_job(base, token, job)["pass"] < 1:
        assert time.monotonic() < deadline
        time.sleep(0.05)
    finished = jobs(env, "finish", job)
    assert finished.returncode == 0, finished.stderr
    rec = wait_done(base, token, job)
    assert 1 <= rec["pass"] < rec["passes"] == 8 and rec["finishing"]
    listed = jobs(env)
    assert f"{rec['pass']}/8" in listed.stdout
