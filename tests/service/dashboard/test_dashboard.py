"""The dashboard (GET /) end to end in headless Chromium, against a real farm on loopback: the
private Redis, the real API in uvicorn (its assembler included), real worker subprocesses.

Each test opens a fresh page on a flushed Redis. Screenshots go to tests/artifacts/. Skipped,
saying why, without playwright-python or Debian's Chromium (`make test` installs both).
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time

import httpx
import numpy as np
import pytest
from browser import (
    TILE,
    TIMEOUT_MS,
    WATCH_FRAMES_JS,
    browser_missing,
    canvas_pixels,
    shot,
    write_scene,
)
from farm_harness import ROOT, Workers

from scenes import feature_scene
from tracer.imageio import read_image
from tracer.tiles import tile_grid
from worker.queue import Queue

CLI_ENV = {k: v for k, v in os.environ.items() if k not in ("RAYFARM_TOKEN", "RAYFARM_SERVER")}
CLI_ENV["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])

_missing = browser_missing()
pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(_missing is not None, reason=f"browser tests: {_missing}"),
]
if _missing is None:
    from playwright.sync_api import expect

CANVAS = "#jv-canvas"


def slow_scene(width: int = 128, height: int = 96, spp: int = 64) -> dict:
    """The feature scene at 128x96: 48 tiles of 16 px. One worker with the native hits stage
    renders it in 0.6 s at spp 64, 2.1 s at 256, ~8.5 s at 1024 (the numpy walk: ~2.5x as long);
    tests that must see a job while it renders ask for the spp that gives them time."""
    doc = feature_scene(width, height)
    doc["image"]["spp"] = spp
    return doc


# -- helpers -------------------------------------------------------------------------------------
def open_dashboard(page, api_server, fragment: str = "", token: str | None = None) -> None:
    """Open the dashboard and sign in with the token (default: the admin's) in its form."""
    page.goto(f"{api_server.url}/{fragment}")
    sign_in(page, token or api_server.admin_token())
    expect(page.locator("#conn")).to_have_text("live")


def sign_in(page, token: str) -> None:
    expect(page.locator("#signin")).to_be_visible()
    page.fill("#signin-token", token)
    page.click("#signin-btn")
    expect(page.locator("#signin")).to_be_hidden()


def start_workers(workers: Workers, queue: Queue, n: int = 1) -> list:
    procs = workers.start(n)
    workers.wait_ready(queue, procs)
    return procs


def submit(api: httpx.Client, doc: dict, **params) -> dict:
    r = api.post("/api/v1/jobs", json=doc, params=params)
    assert r.status_code == 201, r.text
    return r.json()


def dataset(page, name: str, selector: str = CANVAS) -> str:
    return page.eval_on_selector(selector, f"c => c.dataset.{name} || ''")


def wait_canvas(page, condition: str, timeout: float = TIMEOUT_MS) -> None:
    """Wait for a JS condition on the canvas's dataset `d` (tilesDone, previewTiles, final...)."""
    page.wait_for_function(
        f"() => {{ const d = document.querySelector('{CANVAS}').dataset; return {condition}; }}",
        timeout=timeout,
    )


def wait_job(api: httpx.Client, job: str, pred, timeout: float = 30.0) -> dict:
    deadline = time.monotonic() + timeout
    while True:
        body = api.get(f"/api/v1/jobs/{job}").json()
        if pred(body):
            return body
        assert time.monotonic() < deadline, f"job {job} never got there: {body}"
        time.sleep(0.05)


def assert_shows_final_image(page, api: httpx.Client, job: dict, tmp_path) -> None:
    """What the canvas shows is the job's PNG, pixel for pixel, at the tile centres and more."""
    r = api.get(f"/api/v1/jobs/{job['id']}/image", params={"format": "png"})
    assert r.status_code == 200
    (tmp_path / "final.png").write_bytes(r.content)
    png, _ = read_image(tmp_path / "final.png")
    w, h = job["width"], job["height"]
    points = [((x0 + x1) // 2, (y0 + y1) // 2) for x0, y0, x1, y1 in tile_grid(w, h, TILE)]
    points += [(x, y) for x in range(0, w, 7) for y in range(0, h, 11)]
    shown = np.array(canvas_pixels(page, CANVAS, points), dtype=int)
    want = np.array([png[y, x, :3] for x, y in points], dtype=int)
    worst = int(np.abs(shown - want).max())
    assert worst <= 2, f"the canvas differs from the final PNG by up to {worst} levels"


# -- tests ---------------------------------------------------------------------------------------
@pytest.mark.slow
def test_submit_from_the_page_and_watch_it_fill_in_to_done(
    page, api_server, api, workers, queue, tmp_path
):
    """Submitting from the form lists the job and opens it; tiles appear on the canvas while one
    worker renders; at the end the canvas shows the final PNG and offers PNG and EXR."""
    start_workers(workers, queue, 1)
    open_dashboard(page, api_server)
    expect(page.locator("#jobs")).to_contain_text("No jobs yet")
    doc = slow_scene(spp=256)
    page.set_input_files("#scene-file", str(write_scene(tmp_path, "scene.json", doc)))
    page.fill("input[name=name]", "browser render")
    page.click("#submit-btn")

    row = page.locator("#jobs tr[data-job]")
    expect(row).to_have_count(1)
    expect(row).to_contain_text("browser render")
    expect(page.locator("#submit-ok")).to_contain_text("Submitted “browser render” as job")
    job_id = row.get_attribute("data-job")
    expect(page.locator("#job-view")).to_have_attribute("data-job", job_id)

    # Two moments while it renders: more tiles, and different pixels.
    wait_canvas(page, "d.tilesDone >= 2 && d.previewTiles >= 1")
    first_done = int(dataset(page, "tilesDone"))
    first = shot(page, "rendering-1", CANVAS)
    wait_canvas(page, f"d.tilesDone >= {first_done + 4} && d.previewTiles >= {first_done + 1}")
    second = shot(page, "rendering-2", CANVAS)
    total = api.get(f"/api/v1/jobs/{job_id}").json()["tiles_total"]
    assert int(dataset(page, "previewTiles")) < total, "the job finished before the second look"
    assert first != second, "the canvas did not change while tiles were finishing"
    expect(page.locator("#jv-status")).to_have_text("rendering")
    shot(page, "rendering")

    expect(page.locator("#job-view")).to_have_attribute("data-status", "done", timeout=60_000)
    wait_canvas(page, "d.final === '1'")
    expect(page.locator("#jv-tiles")).to_have_text(f"{total} / {total}")
    expect(page.locator("#jv-progress")).to_have_text("100%")
    expect(row.locator(".badge")).to_have_text("done")
    job = api.get(f"/api/v1/jobs/{job_id}").json()
    assert_shows_final_image(page, api, job, tmp_path)
    for fmt, magic in (("png", b"\x89PNG"), ("exr", b"v/1\x01")):
        link = page.locator(f"#jv-{fmt}")
        expect(link).to_be_visible()
        href = link.get_attribute("href")
        assert href == f"/api/v1/jobs/{job_id}/image?format={fmt}"
        assert api.get(href).content[:4] == magic
    assert dataset(page, "duplicates") == "0"
    shot(page, "done")


def test_cancel_a_rendering_job_from_the_page(page, api_server, api, workers, queue):
    """Pick another job in the list, cancel it (two clicks): the page, the list and the API all
    say cancelled, with the tiles that were done kept."""
    start_workers(workers, queue, 1)
    keep = submit(api, slow_scene(64, 48, 16), name="keeps going", priority=-1)
    job = submit(api, slow_scene(spp=1024), name="to cancel")  # still rendering when cancelled
    open_dashboard(page, api_server)
    wait_job(api, job["id"], lambda j: j["tiles_done"] >= 1)
    row = page.locator(f"#jobs tr[data-job='{job['id']}']")
    row.click()
    expect(page.locator("#job-view")).to_have_attribute("data-job", job["id"])
    expect(page.locator("#job-view")).to_have_attribute("data-status", "rendering")
    wait_canvas(page, "d.tilesDone >= 1")

    cancel = page.locator("#jv-cancel")
    cancel.click()
    expect(cancel).to_have_text("Click again to cancel")
    cancel.click()
    expect(page.locator("#job-view")).to_have_attribute("data-status", "cancelled")
    expect(page.locator("#jv-status")).to_have_text("cancelled")
    expect(row).to_have_attribute("data-status", "cancelled")
    expect(cancel).to_be_hidden()
    body = api.get(f"/api/v1/jobs/{job['id']}").json()
    assert body["status"] == "cancelled"
    assert 1 <= body["tiles_done"] < body["tiles_total"]
    shot(page, "cancelled")
    # The other job was not touched, and the worker goes on with it.
    wait_job(api, keep["id"], lambda j: j["status"] == "done")
    expect(page.locator(f"#jobs tr[data-job='{keep['id']}']")).to_have_attribute(
        "data-status", "done"
    )


@pytest.mark.slow
def test_a_killed_worker_is_shown_dead(page, api_server, workers, queue):
    """SIGKILL one of two workers: once its heartbeat key expires (3 × 0.3 s) the table shows it
    dead (not gone), the other alive."""
    victim, survivor = start_workers(workers, queue, 2)
    open_dashboard(page, api_server)
    for proc in (victim, survivor):
        row = page.locator(f"#workers tr[data-worker='{proc.consumer}']")
        expect(row).to_have_attribute("data-alive", "1")
        expect(row).to_contain_text(f"pid {proc.pid}")
    victim.kill9()
    dead = page.locator(f"#workers tr[data-worker='{victim.consumer}']")
    expect(dead).to_have_attribute("data-alive", "0", timeout=10_000)
    expect(dead.locator(".badge")).to_have_text("dead")
    expect(page.locator(f"#workers tr[data-worker='{survivor.consumer}']")).to_have_attribute(
        "data-alive", "1"
    )
    expect(page.locator("#workers-count")).to_have_text("1 alive · 1 dead")
    expect(page.locator("#sum-workers")).to_have_text("1")
    shot(page, "worker-dead", "#workers-card")


def test_a_broken_scene_is_explained_next_to_the_form(page, api_server, api, tmp_path):
    """A scene the server rejects: the reason, in words, where it is, next to the form; nothing
    is queued. The object is counted as the API, `rayfarm submit` and `rayfarm render` count it
    (objects.1, 0-based: the dashboard said "Object 2"). Then a file that is not valid JSON.
    Then a good scene, dropped on the form, goes in and the complaint is gone."""
    open_dashboard(page, api_server)
    bad = slow_scene(32, 24)
    bad["objects"][1]["material"] = "chrome"
    bad_file = write_scene(tmp_path, "bad.json", bad)
    body = api.post("/api/v1/jobs", files={"scene": ("bad.json", bad_file.read_bytes())}).json()
    msg = "unknown material 'chrome' (known: floor, glass, mirror, red)"
    assert body["errors"] == [{"loc": "objects.1.material", "msg": msg}]
    cli = subprocess.run([sys.executable, "-m", "service.cli", "submit", str(bad_file),
                          "--server", api_server.url, "--token", api_server.token],
                         capture_output=True, text=True, timeout=60, env=CLI_ENV)  # fmt: skip
    assert cli.returncode == 1 and f"  objects.1.material: {msg}\n" in cli.stderr
    page.set_input_files("#scene-file", str(bad_file))
    page.click("#submit-btn")
    errors = page.locator("#submit-errors")
    expect(errors).to_be_visible()
    expect(errors).to_contain_text("The scene was not accepted")
    expect(errors).to_contain_text(f"objects.1 › material: {msg}")
    shot(page, "submit-error", "#submit-card")

    page.set_input_files("#scene-file", str(write_scene(tmp_path, "notes.json", '{"camera": ]')))
    expect(errors).to_be_hidden()  # choosing another file clears the old complaint
    page.click("#submit-btn")
    expect(errors).to_be_visible()
    expect(errors).to_contain_text("The scene was not accepted")
    assert api.get("/api/v1/jobs").json() == []
    expect(page.locator("#jobs")).to_contain_text("No jobs yet")

    dropped = page.evaluate_handle(DROP_JS, ["dropped.json", json.dumps(slow_scene(32, 24, 1))])
    page.dispatch_event("#drop", "drop", {"dataTransfer": dropped})
    expect(page.locator("#drop-file")).to_contain_text("dropped.json")
    page.click("#submit-btn")
    expect(page.locator("#submit-ok")).to_contain_text("Submitted “dropped” as job")
    expect(errors).to_be_hidden()
    expect(page.locator("#jobs tr[data-job]")).to_have_count(1)
    assert len(api.get("/api/v1/jobs").json()) == 1


# A DataTransfer holding one file, as a drag and drop from the desktop brings.
DROP_JS = """([name, text]) => {
  const dt = new DataTransfer();
  dt.items.add(new File([text], name, { type: "application/json" }));
  return dt;
}"""


def test_a_thousand_tile_job_does_not_freeze_the_page(page, api_server, api, queue):
    """1,000 tiles committed as fast as Redis takes them (the real protocol, the test as the
    worker): the page keeps drawing frames, stays small, and counts every tile once."""
    doc = feature_scene(320, 200, max_depth=1)
    job = submit(api, doc, tile_size=8, name="thousand tiles")
    assert job["tiles_total"] == 1000
    open_dashboard(page, api_server, f"#job/{job['id']}")
    wait_canvas(page, "d.tilesTotal === '1000'")
    page.evaluate(WATCH_FRAMES_JS)

    started = time.monotonic()
    for _ in range(1000):
        tile = queue.take_new("burst", [job["id"]])
        (x0, y0, x1, y1), t = tile.rect, tile.tile / 1000
        pixels = np.empty((y1 - y0, x1 - x0, 3), "<f4")
        pixels[:] = (t, 0.3 + 0.4 * (tile.tile % 40) / 40, 1 - t)
        assert queue.commit(tile, "burst", pixels.tobytes(), 64, 0.001) == "committed"
    burst_s = time.monotonic() - started

    wait_canvas(page, "d.tilesDone === '1000' && d.final === '1'")
    frames = page.evaluate("() => { window.__frames.on = false; return window.__frames; }")
    nodes = page.evaluate("() => document.getElementsByTagName('*').length")
    shot(page, "thousand-tiles")
    assert dataset(page, "duplicates") == "0"
    # A freeze is a second without a frame; these bounds leave room for a busy test machine.
    assert frames["maxGap"] < 750, f"a {frames['maxGap']:.0f} ms frame gap ({burst_s:.1f} s burst)"
    assert max(frames["longTasks"], default=0) < 500, f"long tasks (ms): {frames['longTasks']}"
    assert nodes < 400, f"{nodes} DOM elements: the tile grid must not be DOM nodes"


def test_the_grid_comes_from_the_tile_list_not_the_capped_event_replay(page, api_server, api,
                                                                        queue):  # fmt: skip
    """A job whose early tile events are gone from the capped events stream (trimmed here, as
    ~10,000 later events would): opened now, its grid still shows every committed tile (from
    GET /jobs/{id}/tiles), then the tiles that follow, each once."""
    job = submit(api, feature_scene(64, 48, max_depth=1), tile_size=8, name="trimmed")
    total = job["tiles_total"]  # 48

    def commit(n: int) -> None:
        for _ in range(n):
            tile = queue.take_new("early", [job["id"]])
            (x0, y0, x1, y1) = tile.rect
            px = np.full((y1 - y0, x1 - x0, 3), 0.5, "<f4")
            assert queue.commit(tile, "early", px.tobytes(), 64, 0.001) == "committed"

    commit(30)
    queue.r.xtrim(f"rf:job:{job['id']}:events", maxlen=0)
    open_dashboard(page, api_server, f"#job/{job['id']}")
    wait_canvas(page, "d.tilesDone === '30'")
    commit(total - 30)
    wait_canvas(page, f"d.tilesDone === '{total}'")
    expect(page.locator("#job-view")).to_have_attribute("data-status", "done", timeout=30_000)
    assert dataset(page, "duplicates") == "0"


@pytest.mark.slow
def test_reconnects_after_the_api_restarts(page, api_server, api, workers, queue, tmp_path):
    """The API goes away mid-job: the page says reconnecting…, and when the API is back its
    streams resume where they were (Last-Event-ID), so every tile is counted exactly once and the
    job is seen to the end; the farm stream is live again too.

    Tiles are committed while the API is down, then the worker is stopped (SIGSTOP) until the
    API is back, so the job cannot end unseen however fast the tracer is (spp 128 took the
    native kernel 1.1 s: less than the API's stop and the page's reconnect): the page must catch
    up on the missed tiles from the resumed stream, then see the rest live."""
    (proc,) = start_workers(workers, queue, 1)
    job = submit(api, slow_scene(spp=512), name="across a restart")
    open_dashboard(page, api_server, f"#job/{job['id']}")
    wait_canvas(page, "d.tilesDone >= 2")

    seen = queue.job(job["id"])["tiles_done"]
    api_server.stop()
    wait_job_offline(queue, job["id"], lambda rec: rec["tiles_done"] >= seen + 2)
    proc.signal(signal.SIGSTOP)
    try:
        conn = page.locator("#conn")
        expect(conn).to_have_text("reconnecting…", timeout=10_000)
        expect(conn).to_have_attribute("data-state", "reconnecting")
        shot(page, "reconnecting")
        before = queue.job(job["id"])["tiles_done"]
        assert before < job["tiles_total"], "the job ended before the worker was stopped"
        api_server.start()
        expect(conn).to_have_text("live", timeout=15_000)
        wait_canvas(page, f"d.tilesDone >= {before}")  # the tiles committed while it was down
    finally:
        proc.signal(signal.SIGCONT)
    wait_canvas(page, f"d.tilesDone >= {before + 1}")
    expect(page.locator("#job-view")).to_have_attribute("data-status", "done", timeout=60_000)
    wait_canvas(page, "d.final === '1'")
    assert dataset(page, "tilesDone") == str(job["tiles_total"])
    assert dataset(page, "duplicates") == "0", "the stream restarted from the first event"
    later = submit(api, slow_scene(32, 24, 1), name="after the restart")
    expect(page.locator(f"#jobs tr[data-job='{later['id']}']")).to_contain_text("after the restart")
    done = api.get(f"/api/v1/jobs/{job['id']}").json()
    assert_shows_final_image(page, api, done, tmp_path)


def wait_job_offline(queue: Queue, job: str, pred, timeout: float = 30.0) -> int:
    """While the API is down: wait on Redis directly; returns the job's tiles_done."""
    deadline = time.monotonic() + timeout
    while not pred(rec := queue.job(job)):
        assert time.monotonic() < deadline, f"job {job} stalled: {rec}"
        time.sleep(0.05)
    return rec["tiles_done"]


def test_sign_in_with_a_token_and_see_only_your_jobs(page, api_server, api):
    """The dashboard asks for a token once: a wrong one is refused in the form; a user's token
    signs in (an HttpOnly session cookie the page's scripts cannot read), shows the user's
    jobs only and no workers; signing out asks for a token again."""
    theirs = submit(api, feature_scene(16, 16), name="admins-job")
    token = api_server.user_token("viewer")
    with api_server.client(token=token) as viewer:
        mine = submit(viewer, feature_scene(16, 16), name="viewers-job")
    page.goto(api_server.url + "/")
    expect(page.locator("#signin")).to_be_visible()
    page.fill("#signin-token", "rf_" + "w" * 43)
    page.click("#signin-btn")
    expect(page.locator("#signin-error")).to_have_text(re.compile("not valid"))
    sign_in(page, token)
    expect(page.locator("#conn")).to_have_text("live")
    expect(page.locator("#me")).to_have_text("viewer (user)")
    expect(page.locator("#jobs")).to_contain_text("viewers-job")
    assert "admins-job" not in page.locator("#jobs").inner_text()
    expect(page.locator("#workers-card")).to_be_hidden()
    cookies = page.context.cookies()
    (session,) = [c for c in cookies if c["name"] == "rf_session"]
    assert session["httpOnly"] and session["sameSite"] == "Strict"
    assert page.evaluate("document.cookie") == ""  # not readable by the page's scripts
    # a job of another user, opened by its address, is not there
    page.goto(f"{api_server.url}/#job/{theirs['id']}")
    expect(page.locator("#conn")).to_have_text("live")
    expect(page.locator("#jv-message")).to_contain_text("does not exist")
    page.goto(f"{api_server.url}/#job/{mine['id']}")
    expect(page.locator("#jv-title")).to_have_text("viewers-job")
    page.click("#signout")
    expect(page.locator("#signin")).to_be_visible()
