"""Issue 12, finding 7 (workers): a worker waits out a Redis that refuses its credentials or is
busy with a long script, with capped exponential backoff, instead of exiting. Real workers
against a private redis-server of the test's own (its password and script limits are changed)."""

from __future__ import annotations

import re

import pytest
from farm_harness import (
    Workers,
    assert_exactly_once,
    assert_identical,
    describe,
    reference,
    stitch,
    submit,
    wait_all_committed,
    wait_for,
    with_spp,
)

from scenes import feature_scene
from worker.queue import Queue
from worker.redis_server import RedisServer

SMALL = with_spp(feature_scene(48, 36), 8)  # 9 tiles of 16 px
BUSY_JOB = with_spp(feature_scene(96, 72), 256)  # 30 tiles, ~1.5 s: still rendering after 2 s
# a script that keeps Redis busy for 2 s (Redis answers BUSY to others after busy-reply-threshold)
BUSY_LUA = """local t0 = redis.call('TIME')
while true do
  local t = redis.call('TIME')
  if (t[1] - t0[1]) * 1000000 + (t[2] - t0[2]) > 2000000 then return 1 end
end"""


@pytest.fixture
def own_redis(tmp_path):
    with RedisServer(tmp_path / "redis", appendonly=False) as server:
        yield server


def delays(log: str, what: str) -> list[float]:
    return [float(d) for d in re.findall(rf"{what}; retrying in ([0-9.]+) s", log)]


def test_worker_waits_out_refused_credentials(own_redis, tmp_path):
    """Redis asks for a password the worker does not have: the worker stays up, says so with a
    growing delay, and works as soon as the password is gone."""
    admin = own_redis.client()
    admin.config_set("requirepass", "s3cret")  # this connection stays authenticated
    with Workers(own_redis.url, tmp_path / "logs", n=1) as farm:
        (proc,) = farm.procs
        what = "Redis refused the credentials"
        wait_for(lambda: len(delays(proc.log(), what)) >= 3, 30, "three retries", farm.describe)
        assert proc.running, proc.log()
        d = delays(proc.log(), what)
        assert d[0] <= d[1] <= d[2] and d[2] > d[0], d  # backing off, not spinning
        admin.config_set("requirepass", "")
        queue = Queue.from_url(own_redis.url)
        farm.wait_ready(queue, timeout=30)
        job = submit(queue, SMALL, 16)
        wait_all_committed(queue, job, 30, lambda: describe(queue, job, workers=farm))
        assert_identical(stitch(queue, job), reference(SMALL, 16))
        assert proc.running


def test_worker_waits_out_a_busy_redis(own_redis, tmp_path):
    """A long Lua script makes Redis answer BUSY while a worker renders a job (its takes and
    commits get BUSY): the worker retries, and the job completes, each tile once."""
    admin = own_redis.client()
    admin.config_set("busy-reply-threshold", 100)  # ms (lua-time-limit before Redis 7)
    queue = Queue.from_url(own_redis.url)
    with Workers(own_redis.url, tmp_path / "logs", n=1) as farm:
        (proc,) = farm.procs
        farm.wait_ready(queue)
        job = submit(queue, BUSY_JOB, 16)

        def diag():
            return describe(queue, job, workers=farm)

        wait_for(lambda: queue.job(job)["tiles_done"] >= 1, 30, "the first tile", diag)
        admin.eval(BUSY_LUA, 0)
        wait_all_committed(queue, job, 60, diag)
        assert delays(proc.log(), "Redis is busy"), proc.log()
        assert proc.running, proc.log()
        assert_exactly_once(queue, [job], diag=diag)
        assert_identical(stitch(queue, job), reference(BUSY_JOB, 16))
