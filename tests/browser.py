"""Helpers for the dashboard's browser tests: headless Chromium through playwright-python,
canvas sampling and screenshots (the API server they drive: farm_harness.ApiServer).

Chromium is Debian's (`apt-get install chromium`, see `make browser`), never a browser that
playwright downloads; it runs with the flags below, so it makes no connection but to the test's
loopback server.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

CHROMIUM = os.environ.get("RAYFARM_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"]
ARTIFACTS = Path(__file__).resolve().parent / "artifacts"
VIEWPORT = {"width": 1440, "height": 960}
TILE = 16  # the dashboard tests' server's default tile size
TIMEOUT_MS = 30_000  # a page's default wait


def browser_missing() -> str | None:
    """Why the browser tests cannot run here, or None."""
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "playwright is not installed (pip install -e '.[dev]' installs it)"
    if not os.access(CHROMIUM, os.X_OK):
        return f"no Chromium at {CHROMIUM} (`make browser`, or apt-get install chromium, as root)"
    return None


def launch(playwright):
    return playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS)


def write_scene(folder: Path, name: str, doc: dict | str) -> Path:
    path = Path(folder) / name
    path.write_text(doc if isinstance(doc, str) else json.dumps(doc), encoding="utf-8")
    return path


def shot(page, name: str, selector: str | None = None) -> bytes:
    """A PNG screenshot (the page, or one element) saved as tests/artifacts/dashboard-NAME.png."""
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    path = ARTIFACTS / f"dashboard-{name}.png"
    target = page.locator(selector) if selector else page
    return target.screenshot(path=str(path))


# Reads the canvas's own pixels (what it shows), at the centres of the given image pixels.
_SAMPLE_JS = """([selector, points]) => {
  const c = document.querySelector(selector);
  const s = Number(c.dataset.scale);
  const data = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;
  return points.map(([x, y]) => {
    const px = Math.min(c.width - 1, Math.floor((x + 0.5) * s));
    const py = Math.min(c.height - 1, Math.floor((y + 0.5) * s));
    const i = (py * c.width + px) * 4;
    return [data[i], data[i + 1], data[i + 2]];
  });
}"""


def canvas_pixels(page, selector: str, points: list[tuple[int, int]]) -> list[list[int]]:
    """RGB (0..255) the canvas shows at each image pixel (x, y)."""
    return page.evaluate(_SAMPLE_JS, [selector, [list(p) for p in points]])


# Watches the main thread: the longest gap between animation frames, and long tasks.
WATCH_FRAMES_JS = """() => {
  const w = (window.__frames = { maxGap: 0, longTasks: [], last: performance.now(), on: true });
  const step = (t) => { w.maxGap = Math.max(w.maxGap, t - w.last); w.last = t;
                        if (w.on) requestAnimationFrame(step); };
  requestAnimationFrame(step);
  new PerformanceObserver((list) => {
    for (const e of list.getEntries()) w.longTasks.push(Math.round(e.duration));
  }).observe({ type: "longtask" });
}"""
