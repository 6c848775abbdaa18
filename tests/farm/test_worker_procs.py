"""`rayfarm worker --procs N` (issue 13, "one World per host"): N consumers on threads of one
process, sharing one built World of the scene, the image bit-identical to a local render."""

from __future__ import annotations

import signal

from farm_harness import Workers, assert_identical, finish, reference, submit, wait_all_committed

from scenes import feature_scene


def test_procs_render_on_threads_that_share_one_world(redis_server, queue, tmp_path):
    doc = feature_scene(96, 72)
    doc["image"]["spp"] = 64
    job = submit(queue, doc, 8)  # 108 tiles, a few seconds: both threads get some
    with Workers(redis_server.url, tmp_path / "w") as workers:
        (proc,) = workers.start(1, args=["--name", "host", "--procs", "2"])
        wait_all_committed(queue, job, 120, workers.describe)
        seen = {w["id"]: w for w in queue.workers()}
        proc.signal(signal.SIGTERM)  # both threads stop after their current tile
        proc.popen.wait(timeout=30)
        log = proc.log()
    assert_identical(finish(queue, job), reference(doc, 8))
    assert {"host-1", "host-2"} <= set(seen), seen
    assert all(seen[w]["pid"] == str(proc.pid) for w in ("host-1", "host-2"))
    assert all(int(seen[w].get("tiles_done") or 0) > 0 for w in ("host-1", "host-2")), seen
    assert log.count("built in") == 1, log  # one World for the two threads
    assert proc.popen.returncode == 0
    assert "worker host-1 stopped" in log and "worker host-2 stopped" in log
    after = {w["id"]: w for w in queue.workers()}
    for w in ("host-1", "host-2"):  # each said it stopped (the dashboard: "exited: stopped")
        assert not after[w]["alive"] and float(after[w]["exited_at"]) > 0
