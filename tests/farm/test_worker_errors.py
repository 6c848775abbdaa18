"""A tile that cannot render fails its job with an error that names the scene's own files, never
the folder the worker keeps them in (issue 12: no server paths in what a client sees)."""

from __future__ import annotations

import json

from tracer.identity import canonical_json, scene_hash
from tracer.loading import load_scene
from worker.loop import Worker, WorkerConfig
from worker.queue import Queue

DOC = {
    "format": "rayfarm/scene@1",
    "camera": {"eye": [0, 0, 4], "look_at": [0, 0, 0], "up": [0, 1, 0], "fov_y_deg": 40},
    "image": {"width": 8, "height": 6, "spp": 1, "max_depth": 1},
    "background": [0, 0, 0],
    "ambient": [0.1, 0.1, 0.1],
    "lights": [],
    "materials": {"m": {}},
    "objects": [{"type": "mesh", "path": "meshes/broken.obj", "material": "m"}],
}


def test_a_failed_tile_names_the_mesh_by_its_upload_path(redis_server, redis_client, tmp_path):
    """The stored scene's mesh is not a mesh: the worker fails the job, and the job's error
    names meshes/broken.obj, not the worker's rayfarm-scenes-* folder."""
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "broken.obj").write_bytes(b"v 0 0\nf 1 2 3 4 5\n\x00\xff")
    scene = load_scene(json.dumps(DOC).encode(), base_dir=tmp_path)
    digest = scene_hash(scene)
    queue = Queue.from_url(redis_server.url)
    queue.put_scene(digest, canonical_json(scene).decode(), {
        "meshes/broken.obj": (tmp_path / "meshes" / "broken.obj").read_bytes()})  # fmt: skip
    job = queue.create_job(digest, 8, 6, 8)
    worker = Worker(Queue.from_url(redis_server.url), WorkerConfig(name="w-errors"))
    try:
        worker.run(max_tiles=1)
        root = str(worker.scenes.root)
    finally:
        worker.scenes.close()
    rec = queue.job(job)
    assert rec["status"] == "failed", rec
    assert "meshes/broken.obj" in rec["error"], rec["error"]
    assert root not in rec["error"] and "rayfarm-scenes-" not in rec["error"], rec["error"]
