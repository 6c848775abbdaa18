"""The dashboard's job controls, task view and workers panel (issue 14) end to end in headless
Chromium against a real farm on loopback (the private Redis, the real API in uvicorn, real
worker subprocesses): pause/resume, retry, delete, priority and name from the job view; the
tile tooltip and the slowest/failed table; drain; no clipped column at 1400 and 1920 px; dead
workers leaving the list after the grace. Fixtures: conftest.py; helpers: test_dashboard.py."""

from __future__ import annotations

import re
import time

import numpy as np
import pytest
from browser import shot
from test_dashboard import (
    CANVAS,
    assert_shows_final_image,
    browser_missing,
    open_dashboard,
    slow_scene,
    start_workers,
    submit,
    wait_canvas,
    wait_job,
)

import worker.queue as queue_module
from scenes import feature_scene

_missing = browser_missing()
pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(_missing is not None, reason=f"browser tests: {_missing}"),
]
if _missing is None:
    from playwright.sync_api import expect

GRACE_S = 60  # workers.js GRACE_S: a dead worker is listed this long after its last heartbeat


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


# -- the task view -------------------------------------------------------------------------------
def test_the_tooltip_shows_a_done_tiles_worker_and_seconds_and_the_table_sorts(
    page, api_server, api, workers, queue
):
    """Hovering a done tile shows its worker and render seconds from its task record; a click
    pins it; the table lists the slowest tiles, re-sorted by clicking its headers."""
    (proc,) = start_workers(workers, queue, 1)
    job = submit(api, slow_scene(64, 48, 64))
    wait_job(api, job["id"], lambda j: j["status"] == "done")
    records = api.get(f"/api/v1/jobs/{job['id']}/tiles", params={"detail": "true"}).json()
    records = records["tiles"]
    assert all(r["state"] == "done" and r["worker"] == proc.consumer for r in records)
    open_dashboard(page, api_server, f"#job/{job['id']}")
    wait_canvas(page, "d.final === '1'")
    expect(page.locator("#jv-tasks tr[data-tile]")).to_have_count(12)

    box = page.locator(CANVAS).bounding_box()
    s = box["width"] / job["width"]
    tile = 5  # column 1, row 1 of the 4 x 3 grid: its centre is at (24, 24)
    page.mouse.move(box["x"] + 24 * s, box["y"] + 24 * s)
    tip = page.locator("#jv-tip")
    expect(tip).to_be_visible()
    expect(tip).to_have_attribute("data-tile", str(tile))
    expect(tip).to_have_attribute("data-state", "done")
    rec = records[tile]
    expect(tip.locator(".tip-worker dd")).to_have_text(proc.consumer)
    expect(tip.locator(".tip-seconds dd")).to_have_text(f"{rec['seconds']:.3f} s")
    expect(tip.locator(".tip-attempts dd")).to_have_text("1")
    page.mouse.click(box["x"] + 24 * s, box["y"] + 24 * s)
    expect(tip).to_have_class(re.compile(r"\bpinned\b"))
    page.mouse.move(box["x"] + 56 * s, box["y"] + 40 * s)  # another tile: the pin holds
    expect(tip).to_have_attribute("data-tile", str(tile))
    page.mouse.move(0, 0)  # off the canvas: still pinned
    expect(tip).to_be_visible()
    shot(page, "tooltip", "#job-view")

    def shown() -> list[int]:
        return [int(t) for t in page.eval_on_selector_all(
            "#jv-tasks tr[data-tile]", "rows => rows.map(r => r.dataset.tile)")]  # fmt: skip

    slowest = sorted(records, key=lambda r: (-r["seconds"], r["tile"]))
    assert shown() == [r["tile"] for r in slowest]
    page.click("#jv-tasks-head th[data-key=seconds] button")
    expect(page.locator("#jv-tasks-head th[data-key=seconds]")).to_have_attribute(
        "aria-sort", "ascending"
    )
    assert shown() == [r["tile"] for r in sorted(records, key=lambda r: (r["seconds"], r["tile"]))]
    page.click("#jv-tasks-head th[data-key=tile] button")
    assert shown() == list(range(12))
    page.click("#jv-tasks-head th[data-key=tile] button")
    assert shown() == list(range(11, -1, -1))


# -- the workers panel ---------------------------------------------------------------------------
def test_drain_a_live_worker_from_the_page(page, api_server, api, workers, queue):
    """Drain one of two idle workers: it exits and shows so; the other stays, idle and saying
    why."""
    victim, survivor = start_workers(workers, queue, 2)
    open_dashboard(page, api_server)
    row = page.locator(f"#workers tr[data-worker='{victim.consumer}']")
    other = page.locator(f"#workers tr[data-worker='{survivor.consumer}']")
    expect(row).to_have_attribute("data-state", "idle")
    expect(other.locator("td").nth(1)).to_have_text("idle: no queued tiles")
    row.locator("button[data-drain]").click()
    expect(row).to_have_attribute("data-state", "exited", timeout=10_000)
    expect(row).to_have_attribute("data-alive", "0")
    expect(row.locator("td").nth(1)).to_have_text("exited: drained")
    expect(row.locator("button[data-drain]")).to_be_hidden()
    deadline = time.monotonic() + 10
    while victim.running:
        assert time.monotonic() < deadline, "the drained worker did not exit"
        time.sleep(0.05)
    assert victim.returncode == 0
    expect(other).to_have_attribute("data-state", "idle")
    expect(other.locator("button[data-drain]")).to_be_visible()
    expect(page.locator("#workers-count")).to_have_text("1 alive · 1 dead")
    assert [
        w["draining"] for w in api.get("/api/v1/workers").json() if w["id"] == victim.consumer
    ] == [True]
    shot(page, "worker-drained", "#workers-card")


def fake_worker(queue, monkeypatch, wid: str, beat_ago_s: float, ttl_s: float, **info) -> None:
    """A worker record written through Queue.heartbeat, as if its last beat was beat_ago_s ago;
    its alive key lasts ttl_s from now."""
    t = time.time() - beat_ago_s
    record = {"host": wid, "pid": 4242, "started_at": repr(t - 5), "current": "",
              "tiles_done": 0, "rays": 0, "rays_per_s": "0.0", **info}  # fmt: skip
    with monkeypatch.context() as m:
        m.setattr(queue_module, "now_s", lambda: t)
        queue.heartbeat(wid, record, ttl_s=ttl_s)


def test_a_dead_worker_leaves_the_list_after_the_grace(page, api_server, api, queue, monkeypatch):
    """Dead workers are listed, saying for how long there has been no heartbeat, until GRACE_S
    after their last one; older ones are not listed at all (nor sent: ?since_s=)."""
    fake_worker(queue, monkeypatch, "old-worker", GRACE_S + 5, 0.05)
    fake_worker(queue, monkeypatch, "leaving-worker", GRACE_S - 20, 0.05)
    fake_worker(queue, monkeypatch, "recent-worker", 0, 0.05)
    time.sleep(0.1)  # the alive keys (50 ms) are gone
    ids = {w["id"]: w for w in api.get("/api/v1/workers").json()}
    assert set(ids) == {"old-worker", "leaving-worker", "recent-worker"}
    assert not any(w["alive"] for w in ids.values())
    listed = api.get("/api/v1/workers", params={"since_s": GRACE_S}).json()
    assert {w["id"] for w in listed} == {"leaving-worker", "recent-worker"}
    assert api.get("/api/v1/workers", params={"since_s": 0}).status_code == 422

    open_dashboard(page, api_server)
    leaving = page.locator("#workers tr[data-worker='leaving-worker']")
    expect(leaving).to_have_attribute("data-state", "gone")
    said = leaving.locator("td").nth(1)
    expect(said).to_have_text(re.compile(r"^gone: no heartbeat for \d+ s$"))
    # 40 s ago when written; the page (a sign-in on a loaded machine) takes some of the 20 s left
    assert GRACE_S - 20 <= int(said.inner_text().split()[-2]) < GRACE_S
    expect(page.locator("#workers tr[data-worker='old-worker']")).to_have_count(0)
    expect(page.locator("#workers-count")).to_have_text("0 alive · 2 dead")
    shot(page, "workers-gone", "#workers-card")
    expect(leaving).to_have_count(0, timeout=30_000)  # 60 s after its last heartbeat
    recent = page.locator("#workers tr[data-worker='recent-worker']")
    expect(recent).to_have_attribute("data-state", "gone")
    expect(recent.locator(".badge")).to_have_text("dead")
    expect(page.locator("#workers-count")).to_have_text("0 alive · 1 dead")


CLIP_JS = """() => {
  const out = [];
  for (const e of document.querySelectorAll(".table-wrap, table th, table td, table td *")) {
    if (!e.getClientRects().length || !e.clientWidth) continue; // hidden, or inline
    if (e.scrollWidth > e.clientWidth) {
      const where = e.closest("table, .table-wrap").className;
      out.push(`${e.tagName.toLowerCase()}.${e.className} in ${where}`
               + ` "${e.textContent.slice(0, 40)}": ${e.scrollWidth} > ${e.clientWidth}`);
    }
  }
  return out;
}"""


@pytest.mark.parametrize("width", [1400, 1920])
def test_no_column_is_clipped(page, api_server, api, workers, queue, monkeypatch, width):
    """At 1400 and 1920 px wide, with busy, idle, draining and dead workers, a long job name, a
    failed job's long error and the task table filled: no table cell (nor anything in one) is
    wider than its box, and no table scrolls sideways."""
    page.set_viewport_size({"width": width, "height": 1000})
    start_workers(workers, queue, 1)
    long_name = "a job with a rather long name, as people give them " * 2
    job = submit(api, slow_scene(spp=1024), name=long_name.strip())
    failed_job(api, queue, slow_scene(64, 48, 16), "tile 3: boom " + "x" * 150)
    fake_worker(queue, monkeypatch, "idle-host-with-a-long-docker-name-0123456789", 0, 30,
                tiles_done=123456, rays=10**9, rays_per_s="12345678.9")  # fmt: skip
    fake_worker(queue, monkeypatch, "draining-host", 0, 30, drain="1", current=f"{job['id']}:40")
    fake_worker(queue, monkeypatch, "dead-host", 20, 0.05, tiles_done=99)
    open_dashboard(page, api_server, f"#job/{job['id']}")
    wait_canvas(page, "d.tilesDone >= 3")
    for state in ("busy", "idle", "draining", "gone"):
        expect(page.locator(f"#workers tr[data-state={state}]")).to_have_count(1)
    expect(page.locator("#jv-tasks tr[data-state=done]").first).to_be_visible()
    page.locator(CANVAS).hover()
    expect(page.locator("#jv-tip")).to_be_visible()
    clipped = page.evaluate(CLIP_JS)
    shot(page, f"width-{width}")
    assert clipped == [], f"clipped at {width} px: {clipped}"


def test_the_task_table_is_fetched_at_most_once_a_second_while_a_thousand_tiles_land(
    page, api_server, api, queue
):
    """1,000 tiles committed as fast as Redis takes them (the test as the worker): the task
    records are fetched again as tiles land, never sooner than a second after the last fetch
    (not per tile), and at the end the table holds the 20 slowest of the 1,000."""
    job = submit(api, feature_scene(320, 200, max_depth=1), tile_size=8, name="thousand tiles")
    assert job["tiles_total"] == 1000
    open_dashboard(page, api_server, f"#job/{job['id']}")
    wait_canvas(page, "d.tilesTotal === '1000'")
    expect(page.locator("#jv-tasks-summary")).to_have_text("slowest 0 of 0 done · 0 failed")
    page.evaluate("() => performance.setResourceTimingBufferSize(100000)")
    for _ in range(1000):
        tile = queue.take_new("burst", [job["id"]])
        (x0, y0, x1, y1) = tile.rect
        pixels = np.full((y1 - y0, x1 - x0, 3), 0.5, "<f4")
        seconds = 0.5 if tile.tile == 777 else 0.001  # one slow tile
        assert queue.commit(tile, "burst", pixels.tobytes(), 64, seconds) == "committed"
    wait_canvas(page, "d.tilesDone === '1000' && d.final === '1'")
    expect(page.locator("#jv-tasks-summary")).to_have_text("slowest 20 of 1000 done · 0 failed")
    starts = page.evaluate(
        """() => performance.getEntriesByType("resource")
                 .filter((e) => e.name.includes("/tiles?detail=true")).map((e) => e.startTime)"""
    )
    gaps = [b - a for a, b in zip(starts, starts[1:], strict=False)]
    assert len(starts) >= 2, f"fetched {len(starts)} times"  # on opening, and after tiles
    assert min(gaps) >= 990, f"fetches {min(gaps):.0f} ms apart: {gaps}"  # 1 s, timer slack 10 ms
    rows = page.eval_on_selector_all(
        "#jv-tasks tr[data-tile]", "rs => rs.map(r => +r.dataset.tile)"
    )
    assert rows[0] == 777 and len(rows) == 20  # the slow one first, then ties by tile index
    assert rows[1:] == [t for t in range(20) if t != 777][:19]
