"""Tiles scheduled by cost (worker/schedule.py): a job's cost probe queues its tiles most
expensive first, exactly in the order tracer.cost's estimates give; the image does not change;
a lost probe is queued again; a probe of a cancelled job queues nothing."""

from __future__ import annotations

import time

import numpy as np
import pytest
from api_client import TILE, decode_image, reference, submit, wait_status
from farm_harness import ApiServer

from scenes import feature_scene, one_scene
from service.settings import Settings
from tracer.cost import RAY_WEIGHTS, probe_costs, probe_points
from tracer.loading import load_scene
from tracer.tiles import Rect, tile_grid
from tracer.whitted import RAY_KINDS, new_stats, trace
from tracer.world import World
from worker.keys import k_job, k_tiles
from worker.queue import PROBE, Queue
from worker.schedule import by_cost


@pytest.fixture(scope="module")
def server(redis_server, tmp_path_factory):
    settings = Settings(redis_url=redis_server.url, data_dir=tmp_path_factory.mktemp("data"),
                        default_tile=TILE, assemble_interval_s=0.05, probe_tiles=2)  # fmt: skip
    srv = ApiServer(settings).start()
    yield srv
    srv.stop()


@pytest.fixture
def api(server, redis_client):
    with server.client() as client:
        yield client


def stream_tiles(queue: Queue, job: str) -> list[int]:
    return [int(f[b"tile"]) for _, f in queue.r.xrange(k_tiles(job))]


def test_by_cost_is_longest_first_and_stable():
    assert by_cost({0: 1.0, 1: 5.0, 2: 1.0, 3: 7.0, 4: 5.0}) == [3, 1, 4, 0, 2]
    assert by_cost({}) == []


def test_probe_points_spread_over_the_tile():
    rows, cols = probe_points(Rect(16, 32, 32, 48))
    assert sorted(set(rows.tolist())) == [34, 40, 45] and sorted(set(cols.tolist())) == [18, 24, 29]
    rows, cols = probe_points(Rect(0, 0, 1, 2))  # a small tile: its own pixels, once each
    assert list(zip(rows.tolist(), cols.tolist(), strict=True)) == [(0, 0), (1, 0)]


def test_the_probe_queues_the_tiles_most_expensive_first(api, redis_server, start_worker):
    doc = feature_scene(64, 48)
    job = submit(api, doc)["id"]
    queue = Queue.from_url(redis_server.url)
    assert stream_tiles(queue, job) == [PROBE]  # one task until the tiles' costs are known
    start_worker(max_tiles=1, name="prober")
    rects = tile_grid(64, 48, TILE)
    costs = probe_costs(World(load_scene(doc)), rects)
    expected = by_cost(dict(enumerate(costs.tolist())))
    queued = []
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and (not queued or queued[0] == PROBE):
        queued = stream_tiles(queue, job)
        time.sleep(0.05)
    assert queued == expected
    assert costs.max() > 2 * costs.min()  # the scene's costs vary (else the order proves nothing)
    rec = queue.job(job)
    assert rec["probe"] == "done" and rec["cost_total"] == pytest.approx(costs.sum())
    assert rec["pass_started_at"] >= rec["started_at"]  # the ETA's clock starts after the probe
    start_worker(name="w1")
    done = wait_status(api, job)
    assert done["progress"] == 1.0
    r = api.get(f"/api/v1/jobs/{job}/image", params={"format": "exr"})
    assert np.array_equal(decode_image(r.content, ".exr"), reference(doc))
    assert queue.job(job)["cost_done"] == pytest.approx(costs.sum())


def test_a_lost_probe_is_queued_again(api, redis_server):
    job = submit(api, feature_scene(64, 48))["id"]
    queue = Queue.from_url(redis_server.url)
    queue.r.xtrim(k_tiles(job), maxlen=0)  # lost with Redis's last second, say
    assert stream_tiles(queue, job) == []
    queue.reconcile(job)
    assert stream_tiles(queue, job) == [PROBE]


def test_a_cancelled_jobs_probe_queues_nothing(api, redis_server):
    job = submit(api, feature_scene(64, 48))["id"]
    queue = Queue.from_url(redis_server.url)
    queue.r.zadd("rf:active", {job: 0})
    probe = queue.take_new("prober", [job])
    assert probe.tile == PROBE
    assert api.post(f"/api/v1/jobs/{job}/cancel").status_code == 200
    assert not queue.end_probe(probe, "prober", [1.0] * 12)
    assert not queue.r.exists(k_tiles(job))  # no stream came back for the cancelled job
    assert queue.r.hget(k_job(job), "probe") == b"pending"


def test_probe_costs_weigh_each_kind_of_ray():
    """A corner tile that sees only the background costs its pixels x spp eye rays (weight 1);
    a tile on a mirror sphere costs what its probe rays traced, each kind at RAY_WEIGHTS."""
    doc = one_scene([{"type": "sphere", "center": [0, 0, 0], "radius": 1, "material": "m"}],
                    {"m": {"color": [1, 1, 1], "kd": 0.5, "kr": 0.5}}, width=64, height=64,
                    spp=4, max_depth=3)  # fmt: skip
    world = World(load_scene(doc))
    corner, centre = Rect(0, 0, 16, 16), Rect(24, 24, 40, 40)
    costs = probe_costs(world, [corner, centre])
    assert costs[0] == 16 * 16 * 4
    rows, cols = probe_points(centre)
    stats = new_stats()
    half = np.full(rows.size, 0.5)
    dirs = world.camera.directions(rows, cols, half, half)
    trace(world, np.broadcast_to(world.camera.eye, dirs.shape).copy(), dirs, stats)
    assert stats["reflected"] > 0 and stats["shadow"] > 0
    per_ray = sum(RAY_WEIGHTS[k] * stats[k] for k in RAY_KINDS) / rows.size
    assert costs[1] == per_ray * 16 * 16 * 4
