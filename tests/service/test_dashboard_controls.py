"""The dashboard's job controls, task view and workers panel (issue 14) end to end in headless
Chromium against a real farm on loopback (the private Redis, the real API in uvicorn, real
worker subprocesses): pause/resume, retry, delete, priority and name from the job view; the
tile tooltip and the slowest/failed table; drain; no clipped column at 1400 and 1920 px; dead
workers leaving the list after the grace. The helpers are test_dashboard.py's."""

from __future__ import annotations

import time

import pytest
from browser import VIEWPORT, launch, shot
from farm_harness import HEARTBEAT_S, ApiServer, Workers
from test_dashboard import (
    TILE,
    TIMEOUT_MS,
    assert_shows_final_image,
    browser_missing,
    open_dashboard,
    slow_scene,
    start_workers,
    submit,
    wait_canvas,
    wait_job,
)

from service.settings import Settings

_missing = browser_missing()
pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(_missing is not None, reason=f"browser tests: {_missing}"),
]
if _missing is None:
    from playwright.sync_api import expect, sync_playwright

GRACE_S = 60  # workers.js GRACE_S: a dead worker is listed this long after its last heartbeat


# -- fixtures (as test_dashboard.py's: a server per module, a fresh page per test) ---------------
@pytest.fixture(scope="module")
def api_server(redis_server, tmp_path_factory):
    settings = Settings(
        redis_url=redis_server.url,
        data_dir=tmp_path_factory.mktemp("dashboard-controls-data"),
        default_tile=TILE,
        assemble_interval_s=0.05,
        keepalive_s=1.0,
    )
    server = ApiServer(settings).start()
    yield server
    server.stop()


@pytest.fixture(scope="module")
def browser():
    with sync_playwright() as p:
        b = launch(p)
        yield b
        b.close()


@pytest.fixture
def api(api_server, redis_client):
    with api_server.client() as client:
        yield client


@pytest.fixture
def page(browser, api):
    """A fresh page; a JavaScript error anywhere fails the test."""
    context = browser.new_context(viewport=VIEWPORT)
    page = context.new_page()
    page.set_default_timeout(TIMEOUT_MS)
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    yield page
    context.close()
    assert not errors, f"JavaScript errors on the page: {errors}"


@pytest.fixture
def workers(redis_server, redis_client, tmp_path):
    with Workers(redis_server.url, tmp_path / "workers", heartbeat_s=HEARTBEAT_S) as farm:
        yield farm


def failed_job(api, queue, doc: dict, error: str = "boom") -> tuple[dict, int]:
    """A job failed by dead-lettering one of its tiles, as a worker gives up on one."""
    job = submit(api, doc)
    t = queue.take_new("faulty", [job["id"]])
    queue.dead_letter(t, "faulty", error)
    wait_job(api, job["id"], lambda j: j["status"] == "failed")
    return job, t.tile


def badge_colour(page, selector: str) -> str:
    return page.eval_on_selector(selector, "e => getComputedStyle(e).color")


# -- job controls --------------------------------------------------------------------------------
def test_pause_a_rendering_job_then_resume_it_to_the_final_image(
    page, api_server, api, workers, queue, tmp_path
):
    """Pause from the page: the badge says paused (its own colour in the list too) and no tile
    of it is taken while the worker renders another job to the end; Resume: it finishes and the
    canvas shows the final image."""
    (proc,) = start_workers(workers, queue, 1)
    job = submit(api, slow_scene(spp=1024), name="to pause")
    open_dashboard(page, api_server, f"#job/{job['id']}")
    expect(page.locator("#job-view")).to_have_attribute("data-status", "rendering")
    wait_canvas(page, "d.tilesDone >= 2")
    expect(page.locator("#jv-resume")).to_be_hidden()
    page.click("#jv-pause")
    expect(page.locator("#jv-status")).to_have_text("paused")
    expect(page.locator("#job-view")).to_have_attribute("data-status", "paused")
    expect(page.locator("#jv-pause")).to_be_hidden()
    expect(page.locator("#jv-resume")).to_be_visible()
    expect(page.locator("#jv-eta")).to_have_text("paused")
    row_badge = f"#jobs tr[data-job='{job['id']}'] .badge"
    expect(page.locator(row_badge)).to_have_text("paused")
    assert api.get(f"/api/v1/jobs/{job['id']}").json()["status"] == "paused"

    # The tile the worker had finishes; then another job renders to the end on the same worker
    # while the paused one gets nothing: tiles_done stopped growing.
    wait_job(api, job["id"], lambda j: j["status"] == "paused")
    other = submit(api, slow_scene(64, 48, 16), name="meanwhile")
    done_before_other = None
    deadline = time.monotonic() + 30
    while done_before_other is None:  # the worker has moved on to the other job
        ws = api.get("/api/v1/workers").json()
        if any(w["current"] and w["current"]["job"] == other["id"] for w in ws):
            done_before_other = api.get(f"/api/v1/jobs/{job['id']}").json()["tiles_done"]
        elif api.get(f"/api/v1/jobs/{other['id']}").json()["status"] == "done":
            done_before_other = api.get(f"/api/v1/jobs/{job['id']}").json()["tiles_done"]
        assert time.monotonic() < deadline, "the worker never took the other job"
        time.sleep(0.02)
    wait_job(api, other["id"], lambda j: j["status"] == "done")
    paused = api.get(f"/api/v1/jobs/{job['id']}").json()
    assert paused["status"] == "paused"
    assert paused["tiles_done"] == done_before_other < paused["tiles_total"]
    expect(page.locator("#jv-tiles")).to_have_text(f"{paused['tiles_done']} / 48")
    list_colour = badge_colour(page, row_badge)
    other_badge = f"#jobs tr[data-job='{other['id']}'] .badge"
    expect(page.locator(other_badge)).to_have_text("done")
    assert list_colour != badge_colour(page, other_badge)
    assert list_colour == "rgb(245, 185, 66)"  # --amber: paused's own colour
    shot(page, "paused")

    page.click("#jv-resume")
    expect(page.locator("#jv-status")).not_to_have_text("paused")
    expect(page.locator("#job-view")).to_have_attribute("data-status", "done", timeout=60_000)
    wait_canvas(page, "d.final === '1'")
    final = api.get(f"/api/v1/jobs/{job['id']}").json()
    assert final["tiles_done"] == final["tiles_total"]
    assert_shows_final_image(page, api, final, tmp_path)
    assert proc.running


def test_retry_a_failed_job_from_the_page_then_delete_it(
    page, api_server, api, workers, queue, tmp_path
):
    """A job failed by a dead-lettered tile: the table lists that tile with its error; Retry
    renders it to the end; Delete (two clicks) removes it: the view closes, the list drops it,
    the API says 404."""
    doc = slow_scene(64, 48, 16)
    job, bad = failed_job(api, queue, doc, "boom: the kernel fell over")
    open_dashboard(page, api_server, f"#job/{job['id']}")
    expect(page.locator("#jv-status")).to_have_text("failed")
    expect(page.locator("#jv-retry")).to_be_visible()
    expect(page.locator("#jv-pause")).to_be_hidden()
    failed_row = page.locator(f"#jv-tasks tr[data-tile='{bad}']")
    expect(failed_row).to_have_attribute("data-state", "failed")
    expect(failed_row).to_contain_text("boom: the kernel fell over")
    expect(failed_row).to_contain_text("faulty")
    expect(page.locator("#jv-tasks tr[data-state='failed']")).to_have_count(1)
    shot(page, "failed-tasks", "#job-view")

    start_workers(workers, queue, 1)
    page.click("#jv-retry")
    expect(page.locator("#job-view")).to_have_attribute("data-status", "done", timeout=60_000)
    wait_canvas(page, "d.final === '1'")
    done = api.get(f"/api/v1/jobs/{job['id']}").json()
    assert done["status"] == "done" and done["tiles_done"] == done["tiles_total"] == 12
    assert_shows_final_image(page, api, done, tmp_path)
    expect(page.locator("#jv-tasks tr[data-state='failed']")).to_have_count(0)
    expect(page.locator("#jv-error")).to_be_hidden()

    delete = page.locator("#jv-delete")
    expect(delete).to_be_visible()
    delete.click()
    expect(delete).to_have_text("Click again to delete")
    assert api.get(f"/api/v1/jobs/{job['id']}").status_code == 200  # one click deletes nothing
    delete.click()
    expect(page.locator("#job-view")).to_be_hidden()
    expect(page.locator(f"#jobs tr[data-job='{job['id']}']")).to_have_count(0)
    assert page.evaluate("location.hash") == ""
    assert api.get(f"/api/v1/jobs/{job['id']}").status_code == 404


def test_priority_and_name_edits_apply_and_bad_ones_are_explained(page, api_server, api):
    """PATCH from the view's fields: the API has the new priority and name afterwards; a priority
    out of range is refused in the message area; once the job is cancelled (elsewhere) only Delete
    and the name are left."""
    job = submit(api, slow_scene(64, 48, 16), name="before", priority=3)
    open_dashboard(page, api_server, f"#job/{job['id']}")
    expect(page.locator("#jv-status")).to_have_text("queued")
    expect(page.locator("#jv-priority")).to_have_value("3")
    expect(page.locator("#jv-name")).to_have_value("before")
    expect(page.locator("#jv-apply")).to_be_disabled()
    page.fill("#jv-priority", "42")
    page.fill("#jv-name", "after")
    page.click("#jv-apply")
    expect(page.locator("#jv-title")).to_have_text("after")
    expect(page.locator("#jv-id")).to_contain_text("priority 42")
    body = api.get(f"/api/v1/jobs/{job['id']}").json()
    assert (body["priority"], body["name"]) == (42, "after")
    expect(page.locator(f"#jobs tr[data-job='{job['id']}'] .job-name")).to_have_text("after")

    page.fill("#jv-priority", "5000")
    page.click("#jv-apply")
    expect(page.locator("#jv-message")).to_have_text(
        "Priority must be a whole number from -1000 to 1000."
    )
    assert api.get(f"/api/v1/jobs/{job['id']}").json()["priority"] == 42

    assert api.post(f"/api/v1/jobs/{job['id']}/cancel").status_code == 200  # elsewhere
    expect(page.locator("#jv-status")).to_have_text("cancelled")
    for gone in ("#jv-pause", "#jv-resume", "#jv-retry", "#jv-cancel", "#jv-priority"):
        expect(page.locator(gone)).to_be_hidden()  # a finished job takes no tiles: no priority
    expect(page.locator("#jv-delete")).to_be_visible()
    expect(page.locator("#jv-name")).to_be_visible()
