"""Progressive jobs across the farm (farm-api.md: POST /jobs?progressive=true, pass / passes,
POST /jobs/{id}/finish): real API, real Redis, real worker threads. The image after the last
pass is bit-identical to the same job rendered without `progressive` (and to render_image); a
finished-early job's image is exactly that of the passes it finished; after pass 1 the preview is
the whole frame; the convergence map is each pixel's samples."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from api_client import TILE, decode_image, read_sse, reference, submit, wait_status

from scenes import feature_scene
from service.imaging import encode_png
from tracer.imageio import linear_to_srgb8
from tracer.loading import load_scene
from tracer.passes import pass_count
from tracer.progressive import render_pass
from tracer.tiles import tile_grid
from tracer.whitted import new_stats
from tracer.world import World

ADAPTIVE = {"min_spp": 4, "max_spp": 32, "threshold": 0.02}


def adaptive_doc(width: int = 48, height: int = 36) -> dict:
    doc = feature_scene(width, height)
    doc["image"]["adaptive"] = dict(ADAPTIVE)
    return doc


def passes_image(doc: dict, last: int) -> tuple[np.ndarray, np.ndarray]:
    """The image and samples per pixel after passes 1..last of every tile, rendered here."""
    world = World(load_scene(doc))
    img = np.zeros((world.height, world.width, 3), np.float32)
    spp = np.zeros((world.height, world.width), np.int64)
    for rect in tile_grid(world.width, world.height, TILE):
        state = None
        for k in range(1, last + 1):
            state = render_pass(world, rect, k, state, new_stats())
        img[rect.y0 : rect.y1, rect.x0 : rect.x1] = state.pixels
        spp[rect.y0 : rect.y1, rect.x0 : rect.x1] = state.spp
    return img, spp


def exr(api, job: str) -> np.ndarray:
    r = api.get(f"/api/v1/jobs/{job}/image", params={"format": "exr"})
    assert r.status_code == 200
    return decode_image(r.content, ".exr")


@pytest.mark.parametrize("image", [{"adaptive": ADAPTIVE}, {"spp": 6}])
def test_last_pass_equals_the_plain_job(api, farm, start_worker, image):
    server, _ = farm
    doc = feature_scene(48, 36)
    doc["image"].update(image)
    start_worker(name="w1")
    start_worker(name="w2")
    job = submit(api, doc, progressive="true")
    planned = pass_count(load_scene(doc).image)
    assert (job["progressive"], job["pass"], job["passes"]) == (True, 0, planned)
    done = wait_status(api, job["id"])
    assert done["pass"] == done["passes"] <= planned and done["progress"] == 1.0
    plain = wait_status(api, submit(api, doc)["id"])
    assert (plain["progressive"], plain["pass"], plain["passes"]) == (False, 1, 1)
    ours = exr(api, job["id"])
    assert np.array_equal(ours, exr(api, plain["id"]))
    assert np.array_equal(ours, reference(doc))
    events = read_sse(server, f"/api/v1/jobs/{job['id']}/events")
    passes = [d["pass"] for _, kind, d in events if kind == "pass"]
    assert passes == list(range(1, done["passes"] + 1))


def test_finish_ends_after_the_current_pass(api, farm, start_worker, redis_client):
    """Finish asked during pass 2: the job ends done after pass 2, its image exactly passes 1-2
    of every tile (rendered here), its convergence map their samples per pixel."""
    doc = adaptive_doc()
    start_worker(name="w1", max_tiles=9)  # pass 1: the 9 tiles of 16x16 of a 48x36 image
    job = submit(api, doc, progressive=True)["id"]
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and api.get(f"/api/v1/jobs/{job}").json()["pass"] < 1:
        time.sleep(0.05)
    rec = api.get(f"/api/v1/jobs/{job}").json()
    assert rec["pass"] == 1 and rec["status"] == "rendering"
    # the whole frame after pass 1: the preview is pass 1's image, every tile of it
    img1, _ = passes_image(doc, 1)
    preview = decode_image(api.get(f"/api/v1/jobs/{job}/preview.png").content, ".png")
    assert np.array_equal(preview, decode_image(encode_png(img1), ".png"))
    r = api.post(f"/api/v1/jobs/{job}/finish")
    assert r.status_code == 200 and r.json()["finishing"] is True
    start_worker(name="w2")
    done = wait_status(api, job)
    assert (done["pass"], done["passes"]) == (2, 5)
    img2, spp2 = passes_image(doc, 2)
    assert np.array_equal(exr(api, job), img2)
    assert not np.array_equal(img2, reference(doc))  # pass 3 would have changed it
    samples = decode_image(api.get(f"/api/v1/jobs/{job}/samples.png").content, ".png")
    expected = linear_to_srgb8(np.repeat((spp2 / 32).astype(np.float32)[:, :, None], 3, 2))
    assert samples.dtype == np.uint8 and np.array_equal(samples, expected)


def test_finish_and_samples_need_a_progressive_job(api):
    job = submit(api, feature_scene(16, 16))["id"]
    r = api.post(f"/api/v1/jobs/{job}/finish")
    assert r.status_code == 409 and "progressive=true" in r.json()["detail"]
    r = api.get(f"/api/v1/jobs/{job}/samples.png")
    assert r.status_code == 409 and "not progressive" in r.json()["detail"]
    assert api.post("/api/v1/jobs/0123456789ab/finish").status_code == 404


@pytest.mark.parametrize("value", ["maybe", "2", "tru"])
def test_progressive_must_be_a_boolean(api, value):
    r = api.post("/api/v1/jobs", json=feature_scene(16, 16), params={"progressive": value})
    assert r.status_code == 422 and "progressive" in r.text
    files = {"scene": ("s.json", b"{}", "application/json")}
    r = api.post("/api/v1/jobs", data={"progressive": value}, files=files)
    assert r.status_code == 422 and "progressive" in r.text


def test_progressive_as_a_form_field(api):
    """The dashboard's form sends it as a multipart part, next to the scene."""
    files = {"scene": ("s.json", json.dumps(feature_scene(16, 16)).encode(), "application/json")}
    r = api.post("/api/v1/jobs", data={"progressive": "true"}, files=files)
    assert r.status_code == 201, r.text
    assert (r.json()["progressive"], r.json()["passes"]) == (True, 1)
