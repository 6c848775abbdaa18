"""A job's prepass (worker/schedule.py, issues 16 and 17's "in the farm"): a scene with
radiosity (or caustics) is solved (its photon map built) once per job, by the worker that takes
the job's first task; the result goes to Redis as plain bytes under its digest, every tile names
that digest, and every worker builds its World from those bytes; the farm's image is
bit-identical to a local render; the job shows the cost."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from api_client import decode_image, reference, submit, wait_status

from scenes import radiosity_scene
from tracer.loading import load_scene
from tracer.photon_map import PhotonMap
from tracer.radiosity import RadiositySolution
from tracer.world import World
from worker.keys import k_job, k_prepass, k_tiles
from worker.queue import PROBE, Queue
from worker.scene_cache import SceneCache

ROOT = Path(__file__).resolve().parents[2]


def test_a_radiosity_job_is_solved_once_and_renders_as_locally(api, redis_server, start_worker):
    doc = radiosity_scene()
    job = submit(api, doc)  # 9 tiles: below any probe size, but the scene needs its prepass
    queue = Queue.from_url(redis_server.url)
    assert [int(f[b"tile"]) for _, f in queue.r.xrange(k_tiles(job["id"]))] == [PROBE]
    start_worker(name="w1")
    start_worker(name="w2")
    done = wait_status(api, job["id"])
    assert done["prepass_s"] is not None and done["prepass_s"] > 0
    stored = queue.get_prepass(job["id"])
    local = World(load_scene(doc))
    theirs = RadiositySolution.from_bytes(stored["radiosity"])
    for name in ("centre", "irradiance", "radiance", "area"):
        assert np.array_equal(getattr(theirs, name), getattr(local.radiosity, name)), name
    assert queue.r.hget(k_job(job["id"]), "prepass").decode() == stored["digest"].decode()
    r = api.get(f"/api/v1/jobs/{job['id']}/image", params={"format": "exr"})
    assert np.array_equal(decode_image(r.content, ".exr"), reference(doc))
    assert api.delete(f"/api/v1/jobs/{job['id']}").status_code == 204
    assert not queue.r.exists(k_prepass(job["id"]))  # deleted with its job


def test_workers_build_the_world_from_the_stored_bytes(api, redis_server):
    """A solution stored for the job (here a doctored one: twice the light) is the one a
    worker's World gets, never a solve of its own."""
    doc = radiosity_scene()
    job = submit(api, doc)["id"]
    queue = Queue.from_url(redis_server.url)
    sol = World(load_scene(doc)).radiosity
    sol.radiance = sol.radiance * 2
    digest = queue.put_prepass(job, {"radiosity": sol.to_bytes()}, 0.5)
    cache = SceneCache(queue)
    try:
        scene_hash = queue.job(job)["scene"]
        world = cache.get(scene_hash, job, digest)
        assert np.array_equal(world.radiosity.radiance, sol.radiance)
        assert cache.get(scene_hash) is not world  # the plain key is another World
        try:
            cache.get(scene_hash, job, "0" * 32)
        except ValueError as exc:
            assert "not the ones its tiles name" in str(exc)
        else:
            raise AssertionError("a digest that is not the job's was accepted")
    finally:
        cache.close()


def test_a_caustics_job_builds_its_photon_map_once(api, redis_server, start_worker):
    """scenes/caustics.json (a glass sphere and a mirror over a floor), small: its photon map is
    built once, stored for the job, and the farm's image equals a local render bit for bit."""
    doc = json.loads((ROOT / "scenes" / "caustics.json").read_text())
    doc["image"].update(width=48, height=36)
    doc["caustics"]["photons"] = 20_000
    job = submit(api, doc)
    start_worker(name="w1")
    start_worker(name="w2")
    done = wait_status(api, job["id"])
    assert done["prepass_s"] > 0
    queue = Queue.from_url(redis_server.url)
    stored = PhotonMap.from_bytes(queue.get_prepass(job["id"])["photons"])
    local = World(load_scene(doc))
    assert len(stored) == len(local.photon_map) > 0
    r = api.get(f"/api/v1/jobs/{job['id']}/image", params={"format": "exr"})
    assert np.array_equal(decode_image(r.content, ".exr"), reference(doc))
