"""The API tests' fixtures: one real uvicorn server per module (its assembler polling fast) on the
private Redis, an admin client of it on a flushed Redis, and real worker threads. Modules that
need another server (test_input.py, dashboard/, ...) define their own."""

from __future__ import annotations

import threading

import pytest
from api_client import (
    NO_PROBE,
    TILE,
    UNPACKED_LIMIT,
    UPLOAD_LIMIT,
)
from farm_harness import ApiServer

from service.settings import Settings
from worker.loop import Worker, WorkerConfig
from worker.queue import Queue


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
        probe_tiles=NO_PROBE,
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
