"""Issue 12, finding 8: storage is reclaimed. A deleted job takes its scene along once no other
job uses it, workers keep no uploaded files after they are done with them, and finished jobs
expire after the retention time (Settings.job_ttl_s). Real Redis, real worker processes."""

from __future__ import annotations

import hashlib
import json
import signal
import time

from farm_harness import Workers, describe, submit, wait_all_committed, with_spp

from scenes import feature_scene
from service.assembler import Assembler
from service.imaging import job_dir
from service.settings import Settings
from worker.queue import Queue, k_scene
from worker.scene_cache import SceneCache

SMALL = with_spp(feature_scene(48, 36), 8)  # 9 tiles of 16 px
BIG = 4 * 1024 * 1024  # bytes of "assets" per scene: what the memory check must see go


def keys(queue: Queue) -> set[bytes]:
    return set(queue.r.scan_iter(count=1000))


def used_memory(queue: Queue) -> int:
    return int(queue.r.info("memory")["used_memory"])


def job_with_pixels(queue: Queue, scene: str) -> str:
    """A 2-tile job with one tile committed, then cancelled (so it can be deleted)."""
    job = queue.create_job(scene, 32, 16, 16)
    tile = queue.take_new("w", [job])
    assert queue.commit(tile, "w", bytes(12 * 16 * 16), 1, 0.1) == "committed"
    assert queue.cancel(job) == "cancelled"
    return job


def test_deleting_every_job_returns_redis_to_its_baseline(redis_server, redis_client):
    """Two jobs share one scene, a third has its own (each scene with 4 MiB of files): deleting a
    job keeps a scene another job still uses, deleting the last one removes it, and once every
    job is deleted the keys are the baseline's and the memory is back within 1 MiB."""
    queue = Queue(redis_client)
    queue.scene_grace_ms = 0  # the scene goes at once
    s1, s2 = "1" * 64, "2" * 64
    queue.put_scene(s1, "{}", {"mesh.ply": b"a" * BIG})
    queue.put_scene(s2, "{}", {"mesh.ply": b"b" * BIG})
    warm = job_with_pixels(queue, s1)  # the farm-wide keys (rf:events, rf:stats) now exist
    assert queue.delete(warm)
    queue.put_scene(s1, "{}", {"mesh.ply": b"a" * BIG})
    baseline_keys = keys(queue) - {k_scene(s1).encode(), k_scene(s2).encode()}
    queue.r.delete(k_scene(s1), k_scene(s2))
    baseline = used_memory(queue)

    queue.put_scene(s1, "{}", {"mesh.ply": b"a" * BIG})
    queue.put_scene(s2, "{}", {"mesh.ply": b"b" * BIG})
    a, b, c = job_with_pixels(queue, s1), job_with_pixels(queue, s1), job_with_pixels(queue, s2)
    assert used_memory(queue) > baseline + 2 * BIG
    assert queue.delete(a)
    assert queue.r.exists(k_scene(s1)), "deleted a scene that job b still uses"
    assert queue.delete(b) and queue.delete(c)
    assert queue.job(a) is None and queue.job(c) is None
    assert keys(queue) == baseline_keys
    assert used_memory(queue) - baseline < 1024 * 1024


def test_an_unused_scene_waits_out_its_grace_for_a_new_job(queue):
    """With the default grace, the last job's delete gives the scene a TTL instead of dropping it
    at once (a submit may have stored the same scene a moment ago); a new job keeps it again."""
    scene = "3" * 64
    queue.put_scene(scene, "{}", {})
    assert queue.delete(job_with_pixels(queue, scene))
    assert 0 < queue.r.pttl(k_scene(scene)) <= queue.scene_grace_ms
    job = queue.create_job(scene, 16, 16, 16)
    assert queue.r.pttl(k_scene(scene)) == -1  # kept for as long as the job is
    assert queue.get_scene(scene) == ("{}", {})
    assert queue.job(job)["status"] == "queued"


def test_scene_cache_evicts_files_and_removes_its_folder(queue, tmp_path):
    """The cache keeps the files of its `capacity` newest scenes only, and close() removes its
    folder."""
    cache = SceneCache(queue, capacity=1, root=tmp_path / "cache")
    docs = [with_spp(feature_scene(8 + i, 8), 1) for i in range(2)]
    hashes = []
    for doc in docs:  # stored as the service does, with one uploaded file each
        h = hashlib.sha256(repr(doc).encode()).hexdigest()
        queue.put_scene(h, json.dumps(doc), {"notes/readme.txt": b"x" * 1000})
        hashes.append(h)
    cache.get(hashes[0])
    (first,) = list((tmp_path / "cache").iterdir())
    assert (first / "notes" / "readme.txt").exists()
    cache.get(hashes[1])
    assert not first.exists(), "an evicted scene's files stayed"
    assert len(list((tmp_path / "cache").iterdir())) == 1
    cache.close()
    assert not (tmp_path / "cache").exists()


def test_a_worker_leaves_no_scene_files_behind(redis_server, queue, tmp_path):
    """A real worker renders a job (its scene cache in its temp dir), then stops on SIGTERM:
    its rayfarm-scenes-* folder is gone."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    with Workers(redis_server.url, tmp_path / "logs", env={"TMPDIR": str(tmp)}) as farm:
        (proc,) = farm.start(1)
        job = submit(queue, SMALL, 16)
        wait_all_committed(queue, job, 30, lambda: describe(queue, job, workers=farm))
        assert [p.name[:15] for p in tmp.iterdir()] == ["rayfarm-scenes-"]
        proc.signal(signal.SIGTERM)
        assert proc.popen.wait(20) == 0, proc.log()
    assert list(tmp.iterdir()) == []


def test_finished_jobs_expire(queue, tmp_path):
    """The assembler's sweep deletes jobs finished longer ago than job_ttl_s, with their files;
    recent and live jobs stay; job_ttl_s = 0 keeps everything."""
    assert Settings().job_ttl_s == 7 * 24 * 3600
    assert Settings.from_env({"RAYFARM_JOB_TTL_S": "0"}).job_ttl_s == 0
    scene = "4" * 64
    queue.put_scene(scene, "{}", {})
    old, recent = job_with_pixels(queue, scene), job_with_pixels(queue, scene)
    live = queue.create_job(scene, 16, 16, 16)
    queue.r.zadd("rf:finished", {old: int((time.time() - 7200) * 1000)})  # finished 2 h ago
    for job in (old, recent):
        job_dir(tmp_path, job).mkdir(parents=True)
    assert Assembler(queue, tmp_path, job_ttl_s=0).sweep() == 0
    assembler = Assembler(queue, tmp_path, job_ttl_s=3600)
    assert assembler.sweep() == 1
    assert queue.job(old) is None and not job_dir(tmp_path, old).exists()
    assert queue.job(recent)["status"] == "cancelled" and job_dir(tmp_path, recent).exists()
    assert queue.job(live)["status"] == "queued"
    assert assembler.sweep() == 0
