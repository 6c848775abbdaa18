"""Helpers for the farm tests: submit a scene, run real worker processes, wait, stitch, compare.

Everything here talks to a real Redis through `worker.queue.Queue` (plus a few read-only
commands on the keys queue.py documents) and runs real `python -m service.cli worker`
subprocesses, and the real API (`ApiServer`). `stitch` assembles a job's image itself from the
committed tiles, independently of the service's assembler.
"""

from __future__ import annotations

import contextlib
import copy
import functools
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path

import httpx
import numpy as np
import redis
import uvicorn
from pydantic import SecretStr

from service.app import create_app
from service.settings import Settings
from service.tokens import ADMIN_NAME, Role, TokenStore, new_token
from tracer.identity import canonical_json, scene_hash
from tracer.loading import load_scene
from tracer.render import render_image
from tracer.tiles import tile_grid
from tracer.world import World
from worker.queue import GROUP, Queue, k_done, k_tiles
from worker.redis_server import free_port

ROOT = Path(__file__).resolve().parent.parent
LEASE_MS = 1500
HEARTBEAT_S = 0.3
HOST = socket.gethostname()


# -- the API server -------------------------------------------------------------------------------
class ApiServer:
    """The real API (uvicorn, assembler included unless the settings say not) in a thread on a
    fixed loopback port, which can be stopped and started again on the same port, like an API
    restart."""

    def __init__(self, settings: Settings) -> None:
        if settings.admin_token is None:  # every API call needs a token: the tests' admin
            settings = settings.model_copy(update={"admin_token": SecretStr(new_token())})
        self.settings = settings
        self.token = settings.admin_token.get_secret_value()
        self._tokens = TokenStore(redis.Redis.from_url(settings.redis_url))
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.server: uvicorn.Server | None = None
        self.thread: threading.Thread | None = None

    def start(self, timeout: float = 15.0, healthy: bool = True) -> ApiServer:
        """Serve, and wait until /healthz answers 200 (healthy=False: answers at all, for an
        API whose Redis is down)."""
        config = uvicorn.Config(
            create_app(self.settings), host="127.0.0.1", port=self.port, log_level="warning",
            timeout_graceful_shutdown=1,
        )  # fmt: skip
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, name="uvicorn", daemon=True)
        self.thread.start()
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                if httpx.get(f"{self.url}/healthz", timeout=1).status_code == 200 or not healthy:
                    return self
            except httpx.TransportError:
                pass
            time.sleep(0.05)
        raise RuntimeError(f"the API did not start on {self.url}")

    @property
    def headers(self) -> dict[str, str]:
        """The admin token's Authorization header (registered again first: tests flush Redis)."""
        return {"Authorization": f"Bearer {self.admin_token()}"}

    def admin_token(self) -> str:
        self._tokens.ensure(ADMIN_NAME, Role.ADMIN, self.token)
        return self.token

    def user_token(self, name: str, role: Role = Role.USER) -> str:
        """A new token named `name` (an old one of that name is replaced)."""
        return self._tokens.create(name, role, replace=True)

    def client(self, path: str = "", token: str | None = None, **kwargs) -> httpx.Client:
        """An httpx client of the API at url + path, with a token (default: the admin's)."""
        kwargs.setdefault("timeout", 30)
        auth = {"Authorization": f"Bearer {token or self.admin_token()}"}
        return httpx.Client(base_url=self.url + path, headers=auth, **kwargs)

    def stop(self) -> None:
        if self.server is not None:
            self.server.should_exit = True
            self.thread.join(15)
            assert not self.thread.is_alive(), "the API server did not stop"
            self.server = None


# -- scenes and jobs ------------------------------------------------------------------------------
def with_spp(doc: dict, spp: int) -> dict:
    doc = copy.deepcopy(doc)
    doc["image"]["spp"] = spp
    return doc


def submit(queue: Queue, doc: dict, tile_size: int, *, priority: int = 0, name: str = "") -> str:
    """Store the scene and queue a job for it, the way the service does; returns the job id."""
    scene = load_scene(doc)
    digest = scene_hash(scene)
    queue.put_scene(digest, canonical_json(scene).decode("utf-8"), {})
    img = scene.image
    return queue.create_job(
        digest, img.width, img.height, tile_size, name=name, priority=priority, spp=img.spp,
        max_depth=img.max_depth,
    )  # fmt: skip


@functools.lru_cache(maxsize=16)
def _reference(doc_json: str, tile_size: int) -> np.ndarray:
    img = render_image(World(load_scene(json.loads(doc_json))), tile_size)
    img.setflags(write=False)
    return img


def reference(doc: dict, tile_size: int) -> np.ndarray:
    """The image rendered in this process (cached: several tests share a scene)."""
    return _reference(json.dumps(doc, sort_keys=True), tile_size)


def stitch(queue: Queue, job: str) -> np.ndarray:
    """float32 (h, w, 3) from the committed tiles; every tile must be there."""
    rec = queue.job(job)
    assert rec is not None, f"job {job} is gone"
    rects = tile_grid(rec["width"], rec["height"], rec["tile_size"])
    pixels = queue.tile_pixels(job)
    missing = sorted(set(range(len(rects))) - set(pixels))
    extra = sorted(set(pixels) - set(range(len(rects))))
    assert not missing and not extra, f"job {job}: tiles missing {missing}, unknown {extra}"
    img = np.full((rec["height"], rec["width"], 3), np.nan, dtype=np.float32)
    for t, (x0, y0, x1, y1) in enumerate(rects):
        data = pixels[t]
        expected = (y1 - y0) * (x1 - x0) * 3 * 4
        assert len(data) == expected, f"job {job} tile {t}: {len(data)} bytes, want {expected}"
        img[y0:y1, x0:x1] = np.frombuffer(data, dtype="<f4").reshape(y1 - y0, x1 - x0, 3)
    return img


def assert_identical(got: np.ndarray, want: np.ndarray, what: str = "image") -> None:
    assert got.shape == want.shape and got.dtype == want.dtype, (
        f"{what}: {got.shape} {got.dtype} vs {want.shape} {want.dtype}"
    )
    if not np.array_equal(got.view(np.uint32), want.view(np.uint32)):
        bad = np.argwhere(np.any(got.view(np.uint32) != want.view(np.uint32), axis=-1))
        raise AssertionError(
            f"{what}: {len(bad)} pixels differ from the local render, first (y, x): "
            f"{bad[:5].tolist()}, max |diff| {float(np.nanmax(np.abs(got - want))):.3g}"
        )


# -- reading the farm's state ---------------------------------------------------------------------
def pending(queue: Queue, job: str) -> list[dict]:
    """The job's delivered, unacknowledged entries: message_id, consumer, times_delivered..."""
    try:
        rows = queue.r.xpending_range(k_tiles(job), GROUP, "-", "+", 10_000)
    except redis.ResponseError:  # no stream (cancelled, failed) or no group
        return []
    return [{k: (v.decode() if isinstance(v, bytes) else v) for k, v in r.items()} for r in rows]


def pending_tiles(queue: Queue, job: str) -> dict[str, int]:
    """{consumer: tile index} for the job's pending entries (a worker holds one at a time)."""
    out = {}
    for p in pending(queue, job):
        entries = queue.r.xrange(k_tiles(job), p["message_id"], p["message_id"])
        if entries:
            out[p["consumer"]] = int(entries[0][1][b"tile"])
    return out


def tile_events(queue: Queue, job: str) -> list[tuple[str, dict]]:
    """The job's `tile` events, in order: (event id, fields)."""
    return [(i, f) for i, f in all_events(queue, job) if f.get("type") == "tile"]


def all_events(queue: Queue, job: str) -> list[tuple[str, dict]]:
    out, last = [], "0-0"
    while True:
        batch = queue.events(job, last, block_ms=None)
        if not batch:
            return out
        out += batch
        last = batch[-1][0]


def event_key(event_id: str) -> tuple[int, int]:
    ms, seq = event_id.split("-")
    return int(ms), int(seq)


def describe(queue: Queue, *jobs: str, workers: Workers | None = None) -> str:
    """Everything useful when a farm test fails."""
    lines = []
    try:
        for job in jobs:
            rec = queue.job(job)
            lines.append(f"job {job}: {rec}")
            if rec is None:
                continue
            lines.append(
                f"  stream length {queue.r.xlen(k_tiles(job))}, pending {pending(queue, job)}"
            )
            lines.append(f"  committed {sorted(queue.committed_tiles(job))}")
            lines.append(
                f"  tile events {[(i, f.get('tile')) for i, f in tile_events(queue, job)]}"
            )
        lines.append(f"active {queue.active_jobs()}  to_assemble {queue.to_assemble()}")
        lines.append(f"dead letters {queue.dead_letters()}")
        lines.append(f"stats {queue.stats()}")
        lines.append(f"workers {queue.workers()}")
    except redis.RedisError as exc:
        lines.append(f"(Redis unreachable: {exc!r})")
    if workers is not None:
        lines.append(workers.describe())
    return "\n".join(lines)


def assert_exactly_once(
    queue: Queue, jobs: Iterable[str], *, farm_total: bool = True, diag: Callable[[], str]
) -> None:
    """No tile lost, none doubled: the done set, the job's counter, the events and (when these
    are the only jobs since the flush) the farm-wide counter all say tiles_total, exactly."""
    jobs = list(jobs)
    grand = 0
    for job in jobs:
        rec = queue.job(job)
        total = rec["tiles_total"]
        grand += total
        done = queue.committed_tiles(job)
        assert done == set(range(total)), f"job {job}: committed {sorted(done)}\n{diag()}"
        assert queue.r.scard(k_done(job)) == total
        assert rec["tiles_done"] == total, (
            f"job {job}: tiles_done {rec['tiles_done']} != tiles_total {total}\n{diag()}"
        )
        events = [int(f["tile"]) for _, f in tile_events(queue, job)]
        assert sorted(events) == list(range(total)), (
            f"job {job}: tile events {sorted(events)} (want each of 0..{total - 1} once)\n{diag()}"
        )
        assert len(queue.tile_pixels(job)) == total
    if farm_total:
        farm = queue.stats().get("tiles_done", 0)
        assert farm == grand, f"rf:stats tiles_done {farm} != {grand}\n{diag()}"


# -- waiting --------------------------------------------------------------------------------------
def wait_for(
    predicate: Callable[[], object],
    timeout: float,
    what: str,
    diag: Callable[[], str] = lambda: "",
    interval: float = 0.02,
):
    """Poll until predicate() is truthy (Redis being down counts as not yet); returns its value."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            value = predicate()
            if value:
                return value
        except redis.ConnectionError:
            pass
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}\n{diag()}")
        time.sleep(interval)


def wait_all_committed(
    queue: Queue, job: str, timeout: float, diag: Callable[[], str] | None = None
) -> dict:
    """Wait until every tile of the job is committed; returns the job record."""

    def complete():
        rec = queue.job(job)
        assert rec is not None, f"job {job} vanished"
        if rec["status"] not in ("queued", "rendering"):
            raise AssertionError(f"job {job} ended {rec['status']} ({rec['error']}):\n"
                                 f"{(diag or (lambda: describe(queue, job)))()}")  # fmt: skip
        return rec if len(queue.committed_tiles(job)) >= rec["tiles_total"] else None

    return wait_for(complete, timeout, f"every tile of job {job}",
                    diag or (lambda: describe(queue, job)))  # fmt: skip


def finish(queue: Queue, job: str) -> np.ndarray:
    """What the assembler does: the job is complete (in rf:assemble); stitch it, mark it done."""
    assert job in queue.to_assemble(), f"job {job} is complete but not in rf:assemble"
    img = stitch(queue, job)
    assert queue.mark_done(job) == "done"
    return img


# -- worker processes -----------------------------------------------------------------------------
class WorkerProc:
    """One `service.cli worker` subprocess, its output in a log file."""

    def __init__(self, popen: subprocess.Popen, log: Path):
        self.popen = popen
        self.log_path = log

    @property
    def pid(self) -> int:
        return self.popen.pid

    @property
    def consumer(self) -> str:
        """Its consumer and worker id (the default: host-pid)."""
        return f"{HOST}-{self.pid}"

    @property
    def running(self) -> bool:
        return self.popen.poll() is None

    @property
    def returncode(self) -> int | None:
        return self.popen.poll()

    def signal(self, sig: int) -> None:
        if self.running:
            self.popen.send_signal(sig)

    def kill9(self) -> int:
        self.signal(signal.SIGKILL)
        return self.popen.wait(10)

    def log(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def __repr__(self) -> str:
        return f"<worker {self.consumer} rc={self.returncode}>"


class Workers:
    """Start and stop real worker processes against a Redis URL.

        with Workers(redis_server.url, tmp_path, n=2) as farm:
            farm.start(1, env={"RAYFARM_FAULT": "crash:3"})

    On exit every worker still running gets SIGCONT (in case a test stopped it) and SIGTERM,
    is waited for, and is SIGKILLed if it does not exit in time."""

    def __init__(self, url: str, log_dir: Path, n: int = 0, *, env: dict | None = None,
                 args: Iterable[str] = (), lease_ms: int = LEASE_MS,
                 heartbeat_s: float = HEARTBEAT_S):  # fmt: skip
        self.url = url
        self.log_dir = Path(log_dir)
        self.n = n
        self.env = dict(env or {})
        self.args = [*args]
        self.lease_ms = lease_ms
        self.heartbeat_s = heartbeat_s
        self.procs: list[WorkerProc] = []

    def start(self, n: int = 1, env: dict | None = None, args: Iterable[str] = ()) -> list:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        full_env = {**os.environ, "REDIS_URL": self.url, "PYTHONUNBUFFERED": "1",
                    **self.env, **(env or {})}  # fmt: skip
        full_env.pop("RAYFARM_LEASE_MS", None)
        full_env["PYTHONPATH"] = os.pathsep.join(
            [str(ROOT), *filter(None, [full_env.get("PYTHONPATH")])]
        )
        cmd = [sys.executable, "-m", "service.cli", "worker", "--lease-ms", str(self.lease_ms),
               "--heartbeat-s", str(self.heartbeat_s), *self.args, *args]  # fmt: skip
        started = []
        for _ in range(n):
            log = self.log_dir / f"worker-{len(self.procs)}.log"
            with open(log, "wb") as out:
                popen = subprocess.Popen(cmd, cwd=ROOT, env=full_env, stdin=subprocess.DEVNULL,
                                         stdout=out, stderr=subprocess.STDOUT)  # fmt: skip
            proc = WorkerProc(popen, log)
            self.procs.append(proc)
            started.append(proc)
        return started

    def wait_ready(self, queue: Queue, procs: Iterable[WorkerProc] | None = None,
                   timeout: float = 30.0) -> None:  # fmt: skip
        """Until each worker has written its first heartbeat (it is then taking tiles)."""
        procs = list(self.procs if procs is None else procs)

        def ready():
            for p in procs:
                if not p.running:
                    raise AssertionError(f"{p} exited before its first heartbeat:\n{p.log()}")
            alive = {w["id"] for w in queue.workers() if w["alive"]}
            return all(p.consumer in alive for p in procs)

        wait_for(ready, timeout, f"{len(procs)} workers to start", self.describe, 0.05)

    def running(self) -> list[WorkerProc]:
        return [p for p in self.procs if p.running]

    def by_consumer(self, consumer: str) -> WorkerProc | None:
        return next((p for p in self.procs if p.consumer == consumer), None)

    def stop_all(self, timeout: float = 20.0) -> None:
        for p in self.running():
            p.signal(signal.SIGCONT)
            p.signal(signal.SIGTERM)
        deadline = time.monotonic() + timeout
        for p in self.procs:
            try:
                p.popen.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.popen.kill()
                p.popen.wait()

    def describe(self) -> str:
        parts = []
        for p in self.procs:
            tail = "\n    ".join(p.log().splitlines()[-15:])
            parts.append(f"--- {p} log tail:\n    {tail}")
        return "\n".join(parts)

    def __enter__(self) -> Workers:
        if self.n:
            self.start(self.n)
        return self

    def __exit__(self, *exc_info) -> None:
        self.stop_all()


# -- the service's periodic reconcile ------------------------------------------------------------
class Reconciler:
    """A thread calling queue.reconcile_all() every `period` seconds, as the service does;
    Redis being down is shrugged off (the next round tries again)."""

    def __init__(self, queue: Queue, period: float = 0.5):
        self.queue = queue
        self.period = period
        self.requeued = 0
        self.errors = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="reconciler", daemon=True)

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            try:
                self.requeued += self.queue.reconcile_all()
            except redis.RedisError:
                self.errors += 1

    def __enter__(self) -> Reconciler:
        self._thread.start()
        return self

    def __exit__(self, *exc_info) -> None:
        self._stop.set()
        self._thread.join(timeout=5)


def reconciler(queue: Queue, period: float = 0.5) -> Reconciler:
    return Reconciler(queue, period)


@contextlib.contextmanager
def redis_back(server):
    """Make sure the session's Redis runs again after a test that killed it."""
    try:
        yield server
    finally:
        if not server.running:
            server.restart()
