"""One Queue serves many worker threads (`rayfarm worker --procs N`): each idle worker holds a
connection while it waits on the farm's events, and redis-py 8 caps a pool at 100 connections
unless told otherwise (found by bench/farm_sim.py: heartbeats failed with MaxConnectionsError)."""

from __future__ import annotations

import threading

from worker.queue import MAX_CONNECTIONS, Queue


def test_a_queue_serves_more_idle_workers_than_redis_pys_default_pool(redis_server, redis_client):
    q = Queue.from_url(redis_server.url, socket_timeout=30)
    assert q.r.connection_pool.max_connections == MAX_CONNECTIONS
    errors: list[BaseException] = []
    waiting = threading.Barrier(121)

    def idle_worker() -> None:
        waiting.wait()
        try:
            q.wait_farm_event("$", 0.5)  # blocks on its own connection, as an idle worker does
        except BaseException as exc:
            errors.append(exc)

    threads = [threading.Thread(target=idle_worker) for _ in range(120)]
    for t in threads:
        t.start()
    waiting.wait()
    for t in threads:
        t.join()
    assert errors == []
    q.r.close()
