"""`rayfarm up` and `rayfarm submit` as a user runs them: real processes, real ports."""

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
from farm_harness import ROOT

from scenes import feature_scene
from tracer.imageio import read_image
from tracer.loading import load_scene
from tracer.render import render_image
from tracer.world import World
from worker.redis_server import free_port

RAYFARM = [sys.executable, "-m", "service.cli"]
# up must start its own Redis; no token but the one up makes
UNSET = ("REDIS_URL", "RAYFARM_TOKEN", "RAYFARM_TOKEN_FILE", "RAYFARM_ADMIN_TOKEN")
ENV = {k: v for k, v in os.environ.items() if k not in UNSET}
# this tree's code in the commands run in tmp_path (a relative PYTHONPATH would miss it)
ENV["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])


def _scene(tmp_path: Path, doc: dict, name: str = "scene.json") -> Path:
    path = tmp_path / name
    path.write_text(json.dumps(doc))
    return path


def _wait_up(port: int, proc: subprocess.Popen, timeout: float = 60.0) -> str:
    base = f"http://127.0.0.1:{port}"
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        assert proc.poll() is None, "rayfarm up exited early"
        try:
            if httpx.get(f"{base}/api/v1/healthz", timeout=1).status_code == 200:
                return base
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise AssertionError("rayfarm up did not come up")


def _children(pid: int) -> list[int]:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout
    return [int(x) for x in out.split()]


@pytest.mark.slow
def test_up_submit_wait_download_then_ctrl_c(tmp_path):
    """One command brings up Redis, the API and workers; submit --wait -o downloads an image
    bit-identical to a local render, with no setup: up made an admin token in its data folder
    (./rayfarm-data/admin.token, 0600) and submit, run in the same folder, found it; Ctrl-C
    (SIGINT) stops every process it started."""
    doc = feature_scene(40, 30)
    scene = _scene(tmp_path, doc)
    port = free_port()
    up = subprocess.Popen([*RAYFARM, "up", "--workers", "2", "--port", str(port)], env=ENV,
                          cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                          text=True)  # fmt: skip
    try:
        base = _wait_up(port, up)
        token_file = tmp_path / "rayfarm-data" / "admin.token"
        assert token_file.stat().st_mode & 0o777 == 0o600
        token = token_file.read_text().strip()
        assert httpx.get(f"{base}/api/v1/jobs").status_code == 401
        kids = _children(up.pid)
        assert len(kids) >= 3  # redis-server and two workers
        for pid in kids:  # the workers hold no token and reach Redis as its ACL user only
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
            if b"redis-server" in cmd:
                assert b"requirepass" not in cmd  # the passwords are in a 0600 file
                continue
            environ = Path(f"/proc/{pid}/environ").read_bytes()
            assert token.encode() not in environ and b"RAYFARM_ADMIN_TOKEN" not in environ
            assert b"\0REDIS_URL=redis://rayfarm-worker:" in b"\0" + environ
        out = tmp_path / "farm.exr"
        res = subprocess.run([*RAYFARM, "submit", str(scene), "--server", base, "--wait", "-o",
                              str(out), "--tile-size", "8"], env=ENV, cwd=tmp_path,
                             capture_output=True, text=True, timeout=120)  # fmt: skip
        assert res.returncode == 0, res.stderr
        assert f"image written to {out}" in res.stdout
        img, _ = read_image(out)
        np.testing.assert_array_equal(img, render_image(World(load_scene(doc)), 8))
        bad = dict(doc, objects=[dict(doc["objects"][0], material="nope")])
        res = subprocess.run([*RAYFARM, "submit", str(_scene(tmp_path, bad, "bad.json")),
                              "--server", base], env=ENV, cwd=tmp_path, capture_output=True,
                             text=True, timeout=60)  # fmt: skip
        assert res.returncode == 1
        assert "objects.0.material" in res.stderr and "Traceback" not in res.stderr
        auth = {"Authorization": f"Bearer {token}"}
        jobs = httpx.get(f"{base}/api/v1/jobs", headers=auth).json()
        assert len(jobs) == 1  # the bad scene queued nothing
    finally:
        up.send_signal(signal.SIGINT)
        try:
            up.wait(timeout=60)
        except subprocess.TimeoutExpired:
            up.kill()
            pytest.fail("rayfarm up did not stop on Ctrl-C")
    assert up.returncode == 0
    printed = up.stdout.read()
    assert printed.count(token) == 1, printed  # shown once, on the first start
    time.sleep(0.5)
    for pid in kids:  # nothing left behind
        assert (
            not Path(f"/proc/{pid}").exists()
            or "zombie" in Path(f"/proc/{pid}/status").read_text().lower()
        ), f"process {pid} survived"


def test_up_exit_when_done_for_scripts(tmp_path):
    """The flag `make run RUN_FLAGS=--exit-when-done` uses: submit, download, stop, exit 0."""
    doc = feature_scene(24, 18)
    out = tmp_path / "out.png"
    res = subprocess.run([*RAYFARM, "up", "--workers", "1", "--port", str(free_port()),
                          "--data", str(tmp_path / "farm"), "--submit",
                          str(_scene(tmp_path, doc)), "-o", str(out), "--exit-when-done"],
                         env=ENV, capture_output=True, text=True, timeout=180)  # fmt: skip
    assert res.returncode == 0, res.stdout + res.stderr
    assert "rayfarm is up: dashboard http://127.0.0.1:" in res.stdout
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
