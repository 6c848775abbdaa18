"""A new user's first hour with the CLI (issue 14, item 5): a busy port, Ctrl-C of `up`,
`render` and `submit --wait`, and `submit -o` with an extension it cannot write. Real
processes, real ports, real signals; Ctrl-C as a terminal sends it, to the whole foreground
process group (os.killpg on a session of its own)."""

from __future__ import annotations

import json
import os
import selectors
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest
from farm_harness import ROOT, ApiServer, with_spp

from scenes import feature_scene
from service.settings import Settings
from worker.redis_server import free_port

RAYFARM = [sys.executable, "-m", "service.cli"]
UNSET = ("REDIS_URL", "RAYFARM_TOKEN", "RAYFARM_TOKEN_FILE", "RAYFARM_ADMIN_TOKEN",
         "RAYFARM_SERVER")  # fmt: skip
# this tree's code, whatever folder a command runs in
ENV = {k: v for k, v in os.environ.items() if k not in UNSET}
ENV["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])
STOP_S = 30  # a hang detector, not a speed target: before the fix up took 64 s with 3 streams


def _scene(tmp_path: Path, doc: dict, name: str = "scene.json") -> Path:
    path = tmp_path / name
    path.write_text(json.dumps(doc))
    return path


def _ctrl_c(proc: subprocess.Popen) -> None:
    os.killpg(proc.pid, signal.SIGINT)  # what the terminal does: every process of the group


def _read_until(proc: subprocess.Popen, stream, text: str, timeout: float = 60) -> str:
    """What `stream` printed up to and including a line containing `text`."""
    seen = ""
    sel = selectors.DefaultSelector()
    sel.register(stream, selectors.EVENT_READ)
    end = time.monotonic() + timeout
    while text not in seen:
        assert time.monotonic() < end, f"no {text!r} in time; so far:\n{seen}"
        if sel.select(timeout=0.5):
            chunk = os.read(stream.fileno(), 65536).decode(errors="replace")
            assert chunk or text in seen, f"{proc.args} ended before {text!r}:\n{seen}"
            seen += chunk
    return seen


def _rest(proc: subprocess.Popen, stream) -> str:
    try:
        proc.wait(timeout=STOP_S)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        pytest.fail(f"{proc.args} did not stop within {STOP_S} s of Ctrl-C")
    return stream.read().decode(errors="replace")


# -- a busy port ----------------------------------------------------------------------------------
def test_up_on_a_busy_port_names_the_holder_and_starts_nothing(tmp_path):
    """Before: up logged uvicorn's bind error, printed "rayfarm is up" with the address of
    whatever held the port, and ran on with no API. Now: exit 1 before Redis or a worker exists,
    naming the port and the process that listens on it (this test's)."""
    port = free_port()
    with socket.socket() as holder:
        holder.bind(("127.0.0.1", port))
        holder.listen()
        res = subprocess.run([*RAYFARM, "up", "--workers", "1", "--port", str(port), "--data",
                              str(tmp_path / "farm")], env=ENV, capture_output=True, text=True,
                             timeout=60)  # fmt: skip
    assert res.returncode == 1, res.stdout + res.stderr
    assert res.stdout == ""  # no "rayfarm is up"
    assert res.stderr.startswith(f"rayfarm up: port {port} (127.0.0.1) is in use by pid "
                                 f"{os.getpid()} ("), res.stderr  # fmt: skip
    assert "--port" in res.stderr and "Traceback" not in res.stderr
    assert len(res.stderr.splitlines()) == 1, res.stderr
    assert not (tmp_path / "farm").exists()  # nothing was started, not even Redis's folder


# -- Ctrl-C -------------------------------------------------------------------------------------
@pytest.mark.slow
def test_ctrl_c_of_up_with_open_event_streams_stops_cleanly(tmp_path):
    """Three open SSE streams (a dashboard) while the terminal's Ctrl-C reaches up, its Redis
    and its workers. Before: 64 s and 251 lines (5 tracebacks: workers killed mid-import and
    restarted, Redis restarted, uvicorn cancelling the streams). Now: the streams end, the
    workers stop in order, and up prints one line."""
    port = free_port()
    up = subprocess.Popen([*RAYFARM, "up", "--workers", "2", "--port", str(port)], env=ENV,
                          cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                          start_new_session=True)  # fmt: skip
    printed = _read_until(up, up.stdout, "Press Ctrl-C to stop.")
    token = (tmp_path / "rayfarm-data" / "admin.token").read_text().strip()
    base = f"http://127.0.0.1:{port}"
    connected, ended = threading.Semaphore(0), []

    def follow(path: str) -> None:
        with httpx.stream("GET", base + path, headers={"Authorization": f"Bearer {token}"},
                          timeout=STOP_S) as r:  # fmt: skip
            assert r.status_code == 200
            for line in r.iter_lines():
                if line.startswith("retry:"):  # its first line: the stream is open
                    connected.release()
        ended.append(path)  # the server ended the stream (no error from a cut connection)

    streams = [threading.Thread(target=follow, args=("/api/v1/events",)) for _ in range(3)]
    for t in streams:
        t.start()
    for _ in streams:
        assert connected.acquire(timeout=30)
    time.sleep(1.0)  # past the backlog: waiting on the broker
    _ctrl_c(up)
    stderr = _rest(up, up.stderr)
    printed += up.stdout.read().decode()
    for t in streams:
        t.join(STOP_S)
    assert up.returncode == 0
    # the workers' own log lines (started, stopped after N tiles) come and go with them
    said = [x for x in stderr.splitlines() if " rayfarm.worker worker " not in x]
    assert said == ["stopping the farm..."], stderr
    assert "Traceback" not in stderr and "exited" not in stderr, stderr
    assert "Traceback" not in printed and printed.endswith("Press Ctrl-C to stop.\n"), printed
    assert ended == ["/api/v1/events"] * 3


@pytest.mark.slow
def test_ctrl_c_of_render_prints_one_line(tmp_path):
    """render's pool processes get the terminal's Ctrl-C too: before, each printed its own
    KeyboardInterrupt traceback; now the parent stops the pool and says one line."""
    doc = with_spp(feature_scene(320, 240), 64)  # seconds of rendering: Ctrl-C comes first
    out = tmp_path / "out.png"
    render = subprocess.Popen([*RAYFARM, "render", str(_scene(tmp_path, doc)), "-o", str(out),
                               "--workers", "2", "--tile-size", "8"], env=ENV,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              start_new_session=True)  # fmt: skip
    printed = _read_until(render, render.stderr, "tile")  # the progress bar: tiles rendering
    time.sleep(0.5)
    _ctrl_c(render)
    printed += _rest(render, render.stderr)
    assert render.returncode == 130, printed
    assert "Traceback" not in printed and "KeyboardInterrupt" not in printed, printed
    assert printed.rstrip("\n").rsplit("\n", 1)[-1].endswith("rayfarm render: interrupted")
    assert not out.exists()


@pytest.fixture
def farm_without_workers(redis_server, redis_client, tmp_path):
    server = ApiServer(Settings(redis_url=redis_server.url, data_dir=tmp_path / "data")).start()
    yield server
    server.stop()


@pytest.mark.slow
def test_ctrl_c_of_submit_wait_says_the_job_renders_on(tmp_path, farm_without_workers):
    """No worker: submit --wait says the job is queued; Ctrl-C then says the job keeps
    rendering and how to cancel it, in one line, and the job is indeed still queued."""
    server = farm_without_workers
    submit = subprocess.Popen([*RAYFARM, "submit", str(_scene(tmp_path, feature_scene(16, 12))),
                               "--server", server.url, "--token", server.token, "--wait"],
                              env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              start_new_session=True)  # fmt: skip
    said = _read_until(submit, submit.stderr, "waiting for a worker")
    with server.client() as api:
        (job,) = api.get("/api/v1/jobs").json()
    assert f"job {job['id']} is queued, waiting for a worker (no tile rendered yet)" in said
    _ctrl_c(submit)
    said += _rest(submit, submit.stderr)
    assert submit.returncode == 130, said
    assert "Traceback" not in said
    last = said.rstrip("\n").rsplit("\n", 1)[-1]
    assert last == (f"rayfarm submit: stopped waiting; job {job['id']} keeps rendering on the "
                    f"farm ({server.url}/). Cancel it with: rayfarm jobs cancel {job['id']}  "
                    f"(or POST {server.url}/api/v1/jobs/{job['id']}/cancel)"), said  # fmt: skip
    with server.client() as api:
        assert api.get(f"/api/v1/jobs/{job['id']}").json()["status"] == "queued"


# -- submit -o ----------------------------------------------------------------------------------
def test_submit_refuses_an_image_extension_before_uploading(tmp_path, farm_without_workers):
    """Before: submit -o x.jpg uploaded, waited for the job, then wrote PNG bytes into x.jpg.
    Now: exit 2 at once, nothing queued, nothing written."""
    server = farm_without_workers
    out = tmp_path / "x.jpg"
    res = subprocess.run([*RAYFARM, "submit", str(_scene(tmp_path, feature_scene(8, 6))),
                          "--server", server.url, "--token", server.token, "-o", str(out)],
                         env=ENV, capture_output=True, text=True, timeout=60)  # fmt: skip
    assert res.returncode == 2, res.stdout + res.stderr
    assert res.stderr == ("rayfarm: the image must end in .png or .exr, not 'x.jpg' (nothing "
                          "was uploaded)\n")  # fmt: skip
    assert not out.exists()
    with server.client() as api:
        assert api.get("/api/v1/jobs").json() == []
    helped = subprocess.run([*RAYFARM, "submit", "--help"], env=ENV, capture_output=True,
                            text=True, timeout=60).stdout  # fmt: skip
    assert "RAYFARM_SERVER" in helped and "RAYFARM_TOKEN" in helped
