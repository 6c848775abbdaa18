"""Issue 14, the last of items 2 and 4, in headless Chromium against a real farm on loopback: the
throughput chart of a page opened after a job rendered is filled from the farm's history at
once (GET /api/v1/throughput), and the task view names the workers kept off a job (its
blocklist; real worker processes, the faulty ones raising on every tile: RAYFARM_FAULT), as
`rayfarm jobs show` does. Fixtures: conftest.py (this module's server samples its history every
0.2 s); helpers: test_dashboard.py."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from api_client import NO_PROBE
from browser import TILE, shot
from farm_harness import ROOT, ApiServer, wait_for
from test_dashboard import (
    CLI_ENV,
    browser_missing,
    open_dashboard,
    slow_scene,
    start_workers,
    submit,
    wait_job,
)

from service.settings import Settings
from worker.queue import BLOCK_AFTER

_missing = browser_missing()
pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(_missing is not None, reason=f"browser tests: {_missing}"),
]
if _missing is None:
    from playwright.sync_api import expect

CHART = "#chart"


@pytest.fixture(scope="module")
def api_server(redis_server, tmp_path_factory):
    """Overrides conftest.py's: the same server, its throughput history sampled every 0.2 s."""
    settings = Settings(redis_url=redis_server.url, data_dir=tmp_path_factory.mktemp("data"),
                        default_tile=TILE, probe_tiles=NO_PROBE, assemble_interval_s=0.05,
                        keepalive_s=1.0, history_period_s=0.2)  # fmt: skip
    server = ApiServer(settings).start()
    yield server
    server.stop()


def history(api) -> dict:
    r = api.get("/api/v1/throughput", params={"since_s": 300})
    assert r.status_code == 200, r.text
    return r.json()


def test_a_page_opened_after_a_job_rendered_shows_its_throughput_at_once(
    page, api_server, api, workers, queue
):
    """A job of 48 tiles renders before the page opens; the page's chart holds, from its first
    answer, points from before it opened with a positive rate of tiles (the job's), and draws
    them; without the history it would start empty and show only the idle farm since."""
    wait_for(lambda: history(api)["samples"], 10, "a first sample (0 tiles)")
    start_workers(workers, queue, 1)
    job = submit(api, slow_scene(spp=64))
    wait_job(api, job["id"], lambda j: j["status"] == "done")
    wait_for(lambda: history(api)["samples"][-1]["tiles_done"] == 48, 10, "the last sample")
    opened_ms = history(api)["now"]["t"] * 1000  # Redis's clock, the chart's

    open_dashboard(page, api_server)
    page.wait_for_function(f"() => document.querySelector('{CHART}').dataset.points > 0")
    d = page.eval_on_selector(CHART, "c => ({...c.dataset})")
    assert float(d["from"]) < opened_ms, d  # from the history, not from the page's own polls
    assert float(d["peak"]) > 0, d  # the job's tiles per second
    # drawn: the line's blue (#4c8dff) is on the canvas
    page.wait_for_function(
        """(sel) => { const c = document.querySelector(sel);
                      const px = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;
                      for (let i = 0; i < px.length; i += 4)
                        if (px[i] < 110 && px[i + 1] > 120 && px[i + 1] < 160 && px[i + 2] > 230)
                          return true;
                      return false; }""",
        arg=CHART,
    )
    shot(page, "chart-history", "#chart-card")


def test_the_task_view_and_jobs_show_name_the_workers_kept_off_the_job(
    page, api_server, api, workers, queue
):
    """A healthy worker renders a long job; two faulty ones (every tile they take raises) are
    each kept off it after BLOCK_AFTER failed tiles. The task view of the open job says so, live,
    naming both; `rayfarm jobs show` lists them; the job renders on."""
    (healthy,) = start_workers(workers, queue, 1)
    job = submit(api, slow_scene(spp=1024), name="with faulty workers")  # ~8.5 s on one worker
    open_dashboard(page, api_server, f"#job/{job['id']}")
    line = page.locator("#jv-blocked")
    expect(line).to_be_hidden()
    names = ["faulty-1", "faulty-2"]
    for name in names:
        workers.start(1, env={"RAYFARM_FAULT": "raise:*"}, args=["--name", name])

    def blocked():
        r = api.get(f"/api/v1/jobs/{job['id']}/tiles", params={"detail": "true"}).json()
        return r["blocked_workers"] == names and r

    detail = wait_for(blocked, 60, "both faulty workers kept off the job", workers.describe)
    assert detail["block_after"] == BLOCK_AFTER == 3
    expect(line).to_be_visible()
    expect(line).to_have_text(
        "kept off this job: faulty-1, faulty-2 (3 of its tiles failed on each)"
    )
    expect(line.locator("[data-worker]")).to_have_count(2)
    assert api.get(f"/api/v1/jobs/{job['id']}").json()["status"] == "rendering"
    shot(page, "blocked-workers", "#job-view")

    env = {**CLI_ENV, "RAYFARM_SERVER": api_server.url, "RAYFARM_TOKEN": api_server.admin_token()}
    cmd = [sys.executable, "-m", "service.cli", "jobs", "show", job["id"]]
    shown = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
    assert shown.returncode == 0, shown.stderr
    out = json.loads(shown.stdout)
    assert out["blocked_workers"] == names
    assert healthy.running
