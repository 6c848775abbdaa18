"""Many event streams at once against the real API and a private Redis (audit finding 5: about
100 concurrent streams exhausted redis-py's connection pool, cutting streams and answering other
requests 500/503).

200 SSE clients watch one job while a worker renders it: every client gets the job's whole
event sequence (as XRANGE has it) up to its final status, ordinary requests keep answering 200,
and the API's Redis connections stay few (the streams share one reader, service/streams.py).
"""

from __future__ import annotations

import asyncio
import json
import threading

import httpx
import pytest
from farm_harness import ApiServer

from scenes import feature_scene
from service.settings import Settings
from worker.loop import Worker, WorkerConfig
from worker.queue import Queue, k_events

STREAMS = 200
REQUESTS = 50  # GET /jobs while the streams are open
MAX_CONNECTIONS = 64  # Redis clients while 200 streams are open: the pool's default is 100
DEADLINE_S = 60.0


async def read_stream(client: httpx.AsyncClient, path: str, connected: list) -> list | str:
    """(id, event) of every event until the server ends the stream; a str if it failed."""
    events: list = []
    current: dict = {}
    try:
        async with client.stream("GET", path) as r:
            if r.status_code != 200:
                return f"status {r.status_code}"
            async for line in r.aiter_lines():
                if line:
                    if not line.startswith(":"):
                        key, _, value = line.partition(":")
                        current[key] = value.lstrip(" ")
                    continue
                if "data" in current:
                    events.append((current.get("id"), current.get("event")))
                    json.loads(current["data"])
                    if len(events) == 1:
                        connected.append(path)
                current = {}
    except httpx.HTTPError as exc:
        return f"{type(exc).__name__}: {exc}"
    return events


def redis_clients(client) -> int:
    return len(client.client_list())


@pytest.mark.slow
def test_200_event_streams_share_a_bounded_number_of_redis_connections(
    redis_server, redis_client, tmp_path
):
    settings = Settings(redis_url=redis_server.url, data_dir=tmp_path, default_tile=16,
                        assemble_interval_s=0.05, keepalive_s=1.0)  # fmt: skip
    server = ApiServer(settings).start()
    worker = Worker(Queue.from_url(redis_server.url),
                    WorkerConfig(lease_ms=2000, heartbeat_s=0.5, name="streams"))  # fmt: skip
    thread = threading.Thread(target=worker.run, daemon=True)
    try:
        job = httpx.post(
            f"{server.url}/api/v1/jobs", json=feature_scene(48, 36), headers=server.headers
        ).json()
        path = f"/api/v1/jobs/{job['id']}/events"

        async def scenario():
            limits = httpx.Limits(max_connections=None, max_keepalive_connections=None)
            async with httpx.AsyncClient(base_url=server.url, timeout=DEADLINE_S, limits=limits,
                                         headers=server.headers) as client:  # fmt: skip
                connected: list = []
                streams = [asyncio.create_task(read_stream(client, path, connected))
                           for _ in range(STREAMS)]  # fmt: skip
                loop = asyncio.get_running_loop()
                deadline = loop.time() + DEADLINE_S
                while len(connected) < STREAMS and loop.time() < deadline:
                    if all(s.done() for s in streams):
                        break
                    await asyncio.sleep(0.05)
                await asyncio.sleep(1.5)  # past a keep-alive period: every stream waits
                open_clients = redis_clients(redis_client)
                answers = await asyncio.gather(
                    *(client.get("/api/v1/jobs") for _ in range(REQUESTS)),
                    return_exceptions=True,
                )
                thread.start()  # the job renders while every stream is open
                done, _ = await asyncio.wait(streams, timeout=DEADLINE_S)
                results = [s.result() if s in done else "still open" for s in streams]
                for s in streams:
                    s.cancel()
                return len(connected), open_clients, answers, results

        connected, open_clients, answers, results = asyncio.run(scenario())
        statuses = [a.status_code if isinstance(a, httpx.Response) else repr(a) for a in answers]
        assert statuses == [200] * REQUESTS
        expected = [(i.decode(), f[b"type"].decode())
                    for i, f in redis_client.xrange(k_events(job["id"]))]  # fmt: skip
        assert expected[-1][1] == "status" and len(expected) == 9 + 3  # 9 tiles, 3 statuses
        failed = [r for r in results if r != expected]
        assert not failed, f"{len(failed)} of {STREAMS} streams differ, e.g. {failed[0]!r}"
        assert connected == STREAMS
        assert open_clients <= MAX_CONNECTIONS, f"{open_clients} Redis clients"
        assert redis_clients(redis_client) <= MAX_CONNECTIONS
    finally:
        worker.stop()
        if thread.is_alive():
            thread.join(10)
        server.stop()
