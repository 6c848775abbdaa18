"""The dashboard tests' fixtures (test_dashboard.py, test_dashboard_controls.py): one real API
server per module on the private Redis (its assembler polling fast), one headless Chromium per
module, and per test an admin client on a flushed Redis, a fresh page (a JavaScript error on it
fails the test) and real worker processes."""

from __future__ import annotations

import pytest
from api_client import NO_PROBE
from browser import TILE, TIMEOUT_MS, VIEWPORT, browser_missing, launch
from farm_harness import HEARTBEAT_S, ApiServer, Workers

from service.settings import Settings

if browser_missing() is None:
    from playwright.sync_api import sync_playwright


@pytest.fixture(scope="module")
def api_server(redis_server, tmp_path_factory):
    settings = Settings(
        redis_url=redis_server.url,
        data_dir=tmp_path_factory.mktemp("dashboard-data"),
        default_tile=TILE,
        probe_tiles=NO_PROBE,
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
