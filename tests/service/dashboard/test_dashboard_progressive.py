"""The dashboard's progressive jobs (issue 15) end to end in headless Chromium against a real
farm on loopback: the form's "progressive" checkbox, the pass shown ("pass 2 of 5", "finishing")
in the job view and the list, the tile grid filling in again each pass, the convergence map
(samples.png) in place of the image, and "Good enough" (POST /jobs/{id}/finish). Fixtures:
conftest.py; helpers: test_dashboard.py."""

from __future__ import annotations

import re

import numpy as np
import pytest
from api_client import decode_image
from browser import shot, write_scene
from test_dashboard import (
    CANVAS,
    assert_shows_final_image,
    browser_missing,
    open_dashboard,
    start_workers,
    submit,
    wait_canvas,
    wait_job,
)

from scenes import feature_scene, radiosity_scene

_missing = browser_missing()
pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(_missing is not None, reason=f"browser tests: {_missing}"),
]
if _missing is None:
    from playwright.sync_api import expect

SAMPLES = "#jv-samples"


def adaptive_scene(width: int, height: int, **adaptive) -> dict:
    doc = feature_scene(width, height)
    doc["image"]["adaptive"] = {"min_spp": 4, "max_spp": 32, "threshold": 0.02, **adaptive}
    return doc


# Every change of the pass line or of the grid's pass / tiles done, as the page drew it.
WATCH_PASSES_JS = """() => {
  const seen = (window.__passes = []);
  const line = document.querySelector("#jv-pass"), canvas = document.querySelector("#jv-canvas");
  const note = () => seen.push({ text: line.hidden ? "" : line.textContent,
    grid: Number(canvas.dataset.pass || 0), done: Number(canvas.dataset.tilesDone || 0) });
  new MutationObserver(note).observe(line, { childList: true, characterData: true, subtree: true });
  new MutationObserver(note).observe(canvas, {
    attributes: true, attributeFilter: ["data-pass", "data-tiles-done"] });
}"""

# The convergence map has loaded: the img shows a decoded samples.png of the job.
MAP_LOADED_JS = """([job, w, h]) => {
  const img = document.querySelector("#jv-samples");
  return !img.hidden && img.complete && img.dataset.loaded === "1"
    && new URL(img.src).pathname === `/api/v1/jobs/${job}/samples.png`
    && img.naturalWidth === w && img.naturalHeight === h;
}"""


def image(api, path: str, fmt: str) -> np.ndarray:
    r = api.get(path)
    assert r.status_code == 200, r.text
    return decode_image(r.content, f".{fmt}")


def map_src(page) -> str:
    return page.eval_on_selector(SAMPLES, "img => img.getAttribute('src') || ''")


def test_a_progressive_job_from_the_form_shows_its_passes_to_the_plain_jobs_image(
    page, api_server, api, workers, queue, tmp_path
):
    """The checkbox sends progressive: the job view says which pass it is in, pass after pass,
    its grid filling in again each pass, to "pass 5 of 5" and done; its image is the plain job's,
    byte for byte, and the canvas shows it; the list shows the pass; the convergence map toggles
    in (samples.png, loaded) and out. A plain job shows none of it."""
    start_workers(workers, queue, 2)
    open_dashboard(page, api_server)
    page.evaluate(WATCH_PASSES_JS)
    doc = adaptive_scene(192, 144)  # 108 tiles; 5 passes, each re-rendering fewer of them
    page.set_input_files("#scene-file", str(write_scene(tmp_path, "scene.json", doc)))
    page.fill("input[name=name]", "in passes")
    page.check("input[name=progressive]")
    page.click("#submit-btn")
    expect(page.locator("#submit-ok")).to_contain_text("Submitted “in passes” as job")

    row = page.locator("#jobs tr[data-job]")
    expect(row).to_have_count(1)
    job_id = row.get_attribute("data-job")
    expect(page.locator("#job-view")).to_have_attribute("data-job", job_id)
    expect(page.locator("#jv-pass")).to_be_visible()
    expect(page.locator("#job-view")).to_have_attribute("data-status", "done", timeout=60_000)
    wait_canvas(page, "d.final === '1'")
    job = api.get(f"/api/v1/jobs/{job_id}").json()
    assert (job["progressive"], job["pass"], job["passes"]) == (True, 5, 5)
    assert job["tiles_done"] == job["tiles_total"] == 108
    expect(page.locator("#jv-pass")).to_have_text("pass 5 of 5")
    expect(page.locator("#jv-tiles")).to_have_text("108 / 108")
    expect(page.locator("#jv-finish")).to_be_hidden()
    expect(row.locator(".job-pass")).to_have_text("pass 5 of 5")
    assert_shows_final_image(page, api, job, tmp_path)

    seen = page.evaluate("window.__passes")
    texts = [s["text"] for s in seen if s["text"]]
    shown = [t for i, t in enumerate(texts) if i == 0 or t != texts[i - 1]]
    # pass after pass, never back, from the first to the last; the page draws once a frame, and
    # a pass that is over within one (a round that refines a few pixels, on a loaded machine)
    # may go by unseen: the passes shown are an increasing run of 1..5 with both ends
    numbers = [int(t.split()[1]) for t in shown]
    assert shown == [f"pass {k} of 5" for k in numbers], shown
    assert numbers == sorted(set(numbers)) and numbers[0] == 1 and numbers[-1] == 5, shown
    assert len(numbers) >= 3, shown  # most passes take several frames
    grids = [s["grid"] for s in seen]
    assert grids == sorted(grids) and {1, 5} <= set(grids), grids
    restarted = 0
    for k in sorted(set(grids) - {1}):  # each later pass's grid fills in, never back
        done = [s["done"] for s in seen if s["grid"] == k]
        assert done == sorted(done), (k, done)
        restarted += done[0] < 108  # seen starting again (a pass within one frame is seen done)
    assert restarted >= 1, grids
    assert (seen[-1]["grid"], seen[-1]["done"]) == (5, 108)
    shot(page, "progressive-done")

    page.click("#jv-show-samples")
    expect(page.locator(SAMPLES)).to_be_visible()
    expect(page.locator(CANVAS)).to_be_hidden()
    expect(page.locator("#jv-samples-legend")).to_be_visible()
    page.wait_for_function(MAP_LOADED_JS, arg=[job_id, 192, 144])
    expect(page.locator("#jv-show-samples")).to_have_attribute("aria-pressed", "true")
    shot(page, "progressive-samples", "#job-view")
    page.click("#jv-show-image")
    expect(page.locator(SAMPLES)).to_be_hidden()
    expect(page.locator(CANVAS)).to_be_visible()
    expect(page.locator("#jv-samples-legend")).to_be_hidden()

    plain = submit(api, doc, name="plain")
    wait_job(api, plain["id"], lambda j: j["status"] == "done")
    for fmt in ("exr", "png"):  # the pixels (the files' metadata name the job)
        ours = image(api, f"/api/v1/jobs/{job_id}/image?format={fmt}", fmt)
        theirs = image(api, f"/api/v1/jobs/{plain['id']}/image?format={fmt}", fmt)
        assert np.array_equal(ours, theirs)
    preview = image(api, f"/api/v1/jobs/{job_id}/preview.png", "png")  # what the canvas drew
    assert np.array_equal(preview, ours)
    page.locator(f"#jobs tr[data-job='{plain['id']}']").click()
    expect(page.locator("#job-view")).to_have_attribute("data-job", plain["id"])
    expect(page.locator("#jv-status")).to_have_text("done")
    for gone in ("#jv-pass", "#jv-map", "#jv-finish"):
        expect(page.locator(gone)).to_be_hidden()
    expect(page.locator(f"#jobs tr[data-job='{plain['id']}'] .job-pass")).to_be_hidden()


def test_good_enough_ends_a_slow_progressive_job_after_its_current_pass(
    page, api_server, api, workers, queue, tmp_path
):
    """One worker on a job of 12 passes, each twice as long as the one before (threshold 0:
    every pixel to max_spp): the map, shown while it renders, is fetched again as tiles come in;
    "Good enough" once pass 1 is over says finishing (and can't be clicked again); the job ends
    done after the pass it was in, short of its last, its final image on the canvas."""
    start_workers(workers, queue, 1)
    doc = adaptive_scene(128, 96, max_spp=4096, threshold=0.0)
    job = submit(api, doc, progressive="true", name="good enough")
    assert job["passes"] == 12
    open_dashboard(page, api_server, f"#job/{job['id']}")
    finish = page.locator("#jv-finish")
    expect(finish).to_be_visible()
    expect(finish).to_have_text("Good enough")
    expect(page.locator("#jv-pass")).to_have_text(re.compile(r"^pass \d+ of 12$"))

    page.click("#jv-show-samples")
    page.wait_for_function(MAP_LOADED_JS, arg=[job["id"], 128, 96])
    first = map_src(page)
    page.wait_for_function(  # a newer map, as tiles came in
        f"([a, w, h]) => ({MAP_LOADED_JS})([a, w, h]) "
        f"&& document.querySelector('{SAMPLES}').getAttribute('src') !== {first!r}",
        arg=[job["id"], 128, 96],
    )
    page.click("#jv-show-image")

    page.wait_for_function("() => document.querySelector('#jv-pass').dataset.pass >= 1")
    expect(finish).to_be_enabled()
    finish.click()
    expect(finish).to_have_text("Finishing…")
    expect(finish).to_be_disabled()
    expect(page.locator("#jv-pass")).to_contain_text("· finishing")
    assert api.get(f"/api/v1/jobs/{job['id']}").json()["finishing"] is True

    expect(page.locator("#job-view")).to_have_attribute("data-status", "done", timeout=60_000)
    wait_canvas(page, "d.final === '1'")
    done = api.get(f"/api/v1/jobs/{job['id']}").json()
    assert done["status"] == "done" and 2 <= done["pass"] < done["passes"] == 12
    expect(page.locator("#jv-pass")).to_have_text(f"pass {done['pass']} of 12 · ended early")
    expect(finish).to_be_hidden()
    row = page.locator(f"#jobs tr[data-job='{job['id']}']")
    expect(row.locator(".job-pass")).to_have_text(f"pass {done['pass']} of 12 · ended early")
    assert_shows_final_image(page, api, done, tmp_path)
    shot(page, "progressive-good-enough")


def test_the_prepass_cost_is_shown_beside_the_tiles(page, api_server, api, workers, queue):
    """A radiosity scene's job: its prepass (the solve, once per job) shows its seconds in the
    job view, as the API has them; a job without one shows none."""
    start_workers(workers, queue, 1)
    job = submit(api, radiosity_scene(), name="lit by radiosity")
    plain = submit(api, feature_scene(32, 24), name="plain")
    done = wait_job(api, job["id"], lambda j: j["status"] == "done")
    wait_job(api, plain["id"], lambda j: j["status"] == "done")
    assert done["prepass_s"] is not None and done["prepass_s"] > 0
    open_dashboard(page, api_server, f"#job/{job['id']}")
    expect(page.locator("#jv-status")).to_have_text("done")
    expect(page.locator("#jv-prepass-s")).to_have_text(f"{done['prepass_s']:.1f} s")
    page.locator(f"#jobs tr[data-job='{plain['id']}']").click()
    expect(page.locator("#job-view")).to_have_attribute("data-job", plain["id"])
    expect(page.locator("#jv-prepass-s")).to_have_text("none")
