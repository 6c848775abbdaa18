"""What the API tests share: the test server's limits, a mesh, and helpers that drive the API over
HTTP (submit, wait, read an SSE stream, render the reference image)."""

from __future__ import annotations

import io
import json
import tempfile
import time
import zipfile
from pathlib import Path

import httpx
import numpy as np
from farm_harness import ApiServer

from scenes import feature_scene
from tracer.imageio import read_image
from tracer.loading import load_scene
from tracer.render import render_image
from tracer.world import World

TILE = 16
# the API tests read a job's queue as created, tile 0 first: their servers queue in row order,
# with no cost probe (Settings.probe_tiles; tests/service/test_schedule.py tests the probe)
NO_PROBE = 1 << 30
UPLOAD_LIMIT = 2 << 20  # lowered so that the 413 test stays small
UNPACKED_LIMIT = 8 << 20
DEADLINE_S = 30.0

# A unit cube as OBJ, 12 triangles, written by hand.
CUBE_OBJ = b"""v -0.5 -0.5 -0.5
v 0.5 -0.5 -0.5
v 0.5 0.5 -0.5
v -0.5 0.5 -0.5
v -0.5 -0.5 0.5
v 0.5 -0.5 0.5
v 0.5 0.5 0.5
v -0.5 0.5 0.5
f 1 3 2
f 1 4 3
f 5 6 7
f 5 7 8
f 1 2 6
f 1 6 5
f 4 7 3
f 4 8 7
f 1 5 8
f 1 8 4
f 2 3 7
f 2 7 6
"""


# -- helpers -----------------------------------------------------------------------------------
def wait_status(api: httpx.Client, job: str, statuses=("done",), timeout: float = DEADLINE_S):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        body = api.get(f"/api/v1/jobs/{job}").json()
        if body["status"] in statuses:
            return body
        if body["status"] in ("failed", "cancelled") and body["status"] not in statuses:
            raise AssertionError(f"job {job} ended {body['status']}: {body['error']}")
        time.sleep(0.05)
    raise AssertionError(f"job {job} still {body['status']} after {timeout} s")


def read_sse(
    server: ApiServer,
    path: str,
    last_id: str | None = None,
    max_events: int | None = None,
    timeout: float = DEADLINE_S,
) -> list[tuple[str | None, str | None, dict]]:
    """Every (id, event, data) of an SSE stream until the server ends it (or max_events)."""
    headers = server.headers | ({"Last-Event-ID": last_id} if last_id else {})
    events, current = [], {}
    with httpx.stream("GET", server.url + path, headers=headers, timeout=timeout) as r:
        assert r.status_code == 200
        assert r.headers["content-type"].startswith("text/event-stream")
        for line in r.iter_lines():
            if not line:
                if "data" in current:
                    events.append((current.get("id"), current.get("event"),
                                   json.loads(current["data"])))  # fmt: skip
                    if len(events) == max_events:
                        break
                current = {}
            elif not line.startswith(":"):
                key, _, value = line.partition(":")
                current[key] = value.lstrip(" ")
    return events


def reference(doc: dict, base_dir: Path | None = None) -> np.ndarray:
    return render_image(World(load_scene(doc, base_dir=base_dir)), TILE)


def submit(api: httpx.Client, doc: dict, **params) -> dict:
    r = api.post("/api/v1/jobs", json=doc, params=params)
    assert r.status_code == 201, r.text
    return r.json()


def mesh_scene(width: int = 32, height: int = 24) -> dict:
    doc = feature_scene(width, height, max_depth=2)
    transform = {"scale": 0.8, "rotate_deg": [0, 30, 0], "translate": [0.3, 0.4, 2.0]}
    doc["objects"].append(
        {"type": "mesh", "path": "meshes/cube.obj", "smooth": False, "material": "red",
         "transform": transform}
    )  # fmt: skip
    return doc


def zip_of(entries: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in entries.items():
            zf.writestr(name, data)
    return buf.getvalue()


def decode_image(data: bytes, suffix: str) -> np.ndarray:
    """The pixels of an image file's bytes (through tracer.imageio.read_image)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"image{suffix}"
        path.write_bytes(data)
        return read_image(path)[0]


def metric_values(text: str) -> dict[str, float]:
    """Prometheus text as {sample name with labels: value} (comments left out)."""
    out = {}
    for line in text.splitlines():
        if line and not line.startswith("#"):
            name, _, value = line.rpartition(" ")
            out[name] = float(value)
    return out
