"""A real multi-host farm on one machine: Redis, the API and two workers each in a network
namespace of their own, joined by veth pairs to a bridge in a sixth, so that every byte between
them crosses a network interface. The test cuts one worker's link in the middle of a tile, sees
the tile go to the other worker once the lease runs out, brings the link back, and checks the
protocol's outcome: every tile committed exactly once (the late result of the cut worker never
counts, whichever way it ends: refused by the commit, or its reply timed out), the image the
local render's, bit for bit, and the cut worker a full member again, rendering a whole second
job on its own.

Topology, all of it inside namespaces this test creates (none has a default route, so nothing
can leave 10.213.77.0/24; the root namespace gets no address and no interface):

    <p>-sw     bridge br0 and one port per host (p-redis, p-api, p-w1, p-w2, p-ctl); no address
    <p>-redis  eth0 10.213.77.1   redis-server --bind 10.213.77.1 --requirepass ... --appendonly yes
    <p>-api    eth0 10.213.77.2   rayfarm serve (API + assembler)
    <p>-w1     eth0 10.213.77.11  rayfarm worker --name mh-w1 --lease-ms 1500 --heartbeat-s 0.3
    <p>-w2     eth0 10.213.77.12  rayfarm worker --name mh-w2 (the same)
    <p>-ctl    eth0 10.213.77.100 the test's own client: one thread of this process that setns()es
                                  into it, so its HTTP and Redis sockets live there

Needs root and iproute2 (`apt-get install -y iproute2`); skipped, saying why, where namespaces
cannot be made. Processes and namespaces are removed in a fixture finaliser, also on failure, and
every process gets SIGKILL if this one dies (PR_SET_PDEATHSIG survives `ip netns exec`'s exec).
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import re
import secrets
import shutil
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import pytest
import redis
from farm_harness import (
    assert_exactly_once,
    assert_identical,
    pending,
    pending_tiles,
    tile_events,
    wait_for,
)

from scenes import feature_scene
from tracer import native
from tracer.imageio import read_image
from tracer.loading import load_scene
from tracer.render import render_image
from tracer.world import World
from worker.queue import Queue
from worker.redis_server import find_redis_server

pytestmark = pytest.mark.slow  # 25-45 s: a farm in six namespaces, a cut link, two jobs

ROOT = Path(__file__).resolve().parents[2]
SUBNET = "10.213.77"
HOSTS = {"redis": 1, "api": 2, "w1": 11, "w2": 12, "ctl": 100}
REDIS_PORT = 6390
API_PORT = 8000
LEASE_MS = 1500
ADMIN_TOKEN = "rf_multihost-admin-token-0123456789abcdefghij"  # the API host's secret
HEARTBEAT_S = 0.3
# 160x120 in 20 px tiles: 48 tiles of 10-200 ms each, ~4 s of one core in all (spp 256 with the
# native hits stage, 48 with the numpy walk), so the cut is likely to catch a worker mid-tile and
# there are tiles left for several tries and for both workers before and after it. Both bounds
# matter: at spp 48 the kernel ends the job (0.7 s) before w1 is seen holding a tile; at spp 256
# the walk's tiles (up to ~2 s) make w2's takeover outlast w1's 5 s socket timeout, so w1's late
# commit fails instead of being refused.
TILE = 20
SCENE = feature_scene(160, 120)
SCENE["image"]["spp"] = 256 if native.load() is not None else 48
AFTER = feature_scene(96, 72)  # the job after the link is back: 30 tiles
AFTER["image"]["spp"] = 16
AFTER_TILE = 16
# what w1's log says of the held tile's late result, for the summary line only: which of these
# happens is a race between w1's commit, its heartbeat and its socket timeout, and the test's
# assertions hold for each
LATE_FATES = {
    "refused": r"job {job} tile {tile}: result \w+, discarded",
    "lease lost": r"job {job} tile {tile}: lease lost",
    "timed out": r"Redis unreachable; retrying",
}
CLONE_NEWNET = 0x40000000
_PR_SET_PDEATHSIG = 1


def addr(host: str) -> str:
    return f"{SUBNET}.{HOSTS[host]}"


def ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=20,
                          check=check)  # fmt: skip


def _die_with_us():
    """preexec_fn: SIGKILL the child when this process dies (start from the main thread)."""

    def preexec() -> None:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)

    return preexec


def _setns(ns: str) -> None:
    """Move the calling thread (only it) into network namespace `ns`."""
    fd = os.open(f"/run/netns/{ns}", os.O_RDONLY)
    try:
        if hasattr(os, "setns"):  # Python 3.12+
            os.setns(fd, CLONE_NEWNET)
        else:
            libc = ctypes.CDLL(None, use_errno=True)
            if libc.setns(fd, CLONE_NEWNET) != 0:
                err = ctypes.get_errno()
                raise OSError(err, f"setns({ns}): {os.strerror(err)}")
    finally:
        os.close(fd)


class Net:
    """The namespaces, the bridge, the veths and the processes in them; `close()` removes all."""

    def __init__(self, tmp: Path):
        self.prefix = f"rfmh{os.getpid()}"
        self.tmp = tmp
        self.namespaces: list[str] = []
        self.procs: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, Path] = {}
        self._ctl: ThreadPoolExecutor | None = None

    def ns(self, host: str) -> str:
        return f"{self.prefix}-{host}"

    def _add_ns(self, host: str) -> str:
        name = self.ns(host)
        ip("netns", "add", name)
        self.namespaces.append(name)
        ip("-n", name, "link", "set", "lo", "up")
        return name

    def build(self) -> None:
        sw = self._add_ns("sw")
        ip("-n", sw, "link", "add", "br0", "type", "bridge")
        ip("-n", sw, "link", "set", "br0", "up")
        for host in HOSTS:
            ns = self._add_ns(host)
            # created inside the switch namespace, the peer straight in the host's: no name or
            # address ever appears in the root namespace
            ip("-n", sw, "link", "add", f"p-{host}", "type", "veth", "peer", "name", "eth0",
               "netns", ns)  # fmt: skip
            ip("-n", sw, "link", "set", f"p-{host}", "master", "br0")
            ip("-n", sw, "link", "set", f"p-{host}", "up")
            ip("-n", ns, "addr", "add", f"{addr(host)}/24", "dev", "eth0")
            ip("-n", ns, "link", "set", "eth0", "up")

    def routes(self, host: str) -> list[dict]:
        return json.loads(ip("-j", "-n", self.ns(host), "route", "show").stdout or "[]")

    def counters(self, host: str) -> dict[str, int]:
        """eth0's rx/tx bytes in the host's namespace."""
        link = json.loads(ip("-j", "-s", "-n", self.ns(host), "link", "show", "eth0").stdout)[0]
        stats = link.get("stats64") or link["stats"]
        return {"rx": int(stats["rx"]["bytes"]), "tx": int(stats["tx"]["bytes"])}

    def link(self, host: str, state: str) -> None:
        """Pull (down) or plug back (up) the host's cable: its port on the bridge."""
        ip("-n", self.ns("sw"), "link", "set", f"p-{host}", state)

    def spawn(self, host: str, name: str, cmd: list[str], env: dict[str, str]) -> None:
        log = self.tmp / f"{name}.log"
        self.logs[name] = log
        full_env = {**os.environ, "PYTHONUNBUFFERED": "1", **env}
        full_env["PYTHONPATH"] = os.pathsep.join(
            [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]
        )
        with open(log, "wb") as out:
            self.procs[name] = subprocess.Popen(
                ["ip", "netns", "exec", self.ns(host), *cmd], cwd=ROOT, env=full_env,
                stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                preexec_fn=_die_with_us(),
            )  # fmt: skip

    def log(self, name: str) -> str:
        try:
            return self.logs[name].read_text(errors="replace")
        except (KeyError, OSError):
            return ""

    def check_running(self) -> None:
        for name, p in self.procs.items():
            if p.poll() is not None:
                raise AssertionError(f"{name} exited ({p.returncode}):\n{self.log(name)[-3000:]}")

    def describe(self) -> str:
        parts = []
        for name in self.procs:
            tail = "\n    ".join(self.log(name).splitlines()[-12:])
            parts.append(f"--- {name} (rc={self.procs[name].poll()}) log tail:\n    {tail}")
        return "\n".join(parts)

    def ctl(self, fn, *args, **kwargs):
        """Run fn in the ctl host's namespace (one thread of this process, always the same)."""
        if self._ctl is None:
            self._ctl = ThreadPoolExecutor(
                1, thread_name_prefix="ctl-netns", initializer=_setns, initargs=(self.ns("ctl"),)
            )
        return self._ctl.submit(fn, *args, **kwargs).result()

    def close(self) -> None:
        for p in self.procs.values():  # workers finish their tile on SIGTERM
            with contextlib.suppress(ProcessLookupError):
                p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + 10
        for p in self.procs.values():
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)
        if self._ctl is not None:
            self._ctl.shutdown(wait=True)
        for ns in reversed(self.namespaces):  # deleting a namespace deletes its veth ends
            ip("netns", "del", ns, check=False)
        self.namespaces.clear()


def _remove_stale() -> None:
    """Namespaces left by an earlier run of this test that was killed (its pid is gone)."""
    for line in ip("netns", "list", check=False).stdout.splitlines():
        m = re.match(r"(rfmh(\d+)-\w+)", line)
        if m and not Path(f"/proc/{m[2]}").exists():
            ip("netns", "del", m[1], check=False)


def _skip_reason() -> str | None:
    if not sys.platform.startswith("linux"):
        return "network namespaces need Linux"
    if os.geteuid() != 0:
        return "needs root to create network namespaces (CI runs as root)"
    if shutil.which("ip") is None:
        return "needs iproute2's `ip` (apt-get install -y iproute2)"
    probe = f"rfmh-probe-{os.getpid()}"
    res = ip("netns", "add", probe, check=False)
    if res.returncode != 0:
        return f"`ip netns add` fails here: {res.stderr.strip()}"
    ip("netns", "del", probe, check=False)
    return None


@pytest.fixture
def net(tmp_path):
    reason = _skip_reason()
    if reason:
        pytest.skip(reason)
    _remove_stale()
    n = Net(tmp_path)
    try:
        n.build()
        yield n
    finally:
        n.close()


def test_multihost_link_cut_mid_tile(net, tmp_path):
    t_start = time.monotonic()
    for host in HOSTS:  # nothing can be sent outside the test's subnet
        dests = {r["dst"] for r in net.routes(host)}
        assert dests == {f"{SUBNET}.0/24"}, f"{host}: unexpected routes {dests}"

    # -- Redis, API, workers, each on its own host --------------------------------------------
    password = secrets.token_hex(16)
    url = f"redis://:{password}@{addr('redis')}:{REDIS_PORT}/0"
    (tmp_path / "redis").mkdir()
    net.spawn("redis", "redis", [
        find_redis_server(), "--bind", addr("redis"), "--port", str(REDIS_PORT),
        "--appendonly", "yes", "--appendfsync", "everysec", "--save", "",
        "--dir", str(tmp_path / "redis"), "--requirepass", password, "--daemonize", "no",
    ], {})  # fmt: skip
    queue = net.ctl(Queue.from_url, url)

    def redis_up():
        net.check_running()
        return queue.ping()

    net.ctl(wait_for, redis_up, 15, "Redis to answer on its host", net.describe, 0.05)

    net.spawn("api", "api", [
        sys.executable, "-m", "service.cli", "serve", "--host", addr("api"),
        "--port", str(API_PORT),
    ], {"REDIS_URL": url, "RAYFARM_DATA": str(tmp_path / "images"),
        "RAYFARM_ADMIN_TOKEN": ADMIN_TOKEN})  # fmt: skip
    base = f"http://{addr('api')}:{API_PORT}/api/v1"
    http = net.ctl(
        httpx.Client, base_url=base, timeout=30, headers={"Authorization": f"Bearer {ADMIN_TOKEN}"}
    )

    def api_up():
        net.check_running()
        try:
            return http.get("/healthz").status_code == 200
        except httpx.HTTPError:
            return False

    net.ctl(wait_for, api_up, 30, "the API to be healthy on its host", net.describe, 0.1)

    worker_args = ["--lease-ms", str(LEASE_MS), "--heartbeat-s", str(HEARTBEAT_S)]
    for w in ("w1", "w2"):
        net.spawn(w, w, [sys.executable, "-m", "service.cli", "worker", "--name", f"mh-{w}",
                         *worker_args], {"REDIS_URL": url})  # fmt: skip

    def alive() -> set[str]:
        return {w["id"] for w in queue.workers() if w["alive"]}

    def workers_up():
        net.check_running()
        return {"mh-w1", "mh-w2"} <= alive()

    net.ctl(wait_for, workers_up, 30, "both workers' first heartbeat", net.describe, 0.05)

    # -- submit through the API ----------------------------------------------------------------
    def submit(doc: dict, tile: int) -> tuple[str, int]:
        r = http.post("/jobs", params={"tile_size": tile}, content=json.dumps(doc),
                      headers={"content-type": "application/json"})  # fmt: skip
        assert r.status_code == 201, r.text
        return r.json()["id"], r.json()["tiles_total"]

    def finished(job_id: str) -> dict:
        def done():
            net.check_running()
            rec = http.get(f"/jobs/{job_id}").json()
            assert rec["status"] in ("queued", "rendering", "done"), rec
            return rec if rec["status"] == "done" else None

        return wait_for(done, 60, f"job {job_id} to be done", diag, 0.1)

    def image(job_id: str, doc: dict, tile: int) -> int:
        """Download the job's EXR through the API; it must be the local render, bit for bit."""
        img = net.ctl(http.get, f"/jobs/{job_id}/image", params={"format": "exr"})
        assert img.status_code == 200, img.text
        path = tmp_path / f"{job_id}.exr"
        path.write_bytes(img.content)
        got, _meta = read_image(path)
        want = render_image(World(load_scene(doc)), tile)
        assert_identical(got, want, f"the multi-host farm's image of job {job_id}")
        return len(img.content)

    job, total = net.ctl(submit, SCENE, TILE)

    def diag() -> str:
        try:
            state = f"job {queue.job(job)}\npending {pending_tiles(queue, job)}"
        except redis.RedisError as exc:
            state = f"(Redis unreachable: {exc!r})"
        return f"{state}\n{net.describe()}"

    def events_by_tile() -> dict[int, str]:
        return {int(f["tile"]): f["worker"] for _, f in tile_events(queue, job)}

    # -- cut w1's cable while it holds an uncommitted tile (after it committed a few) ----------
    def w1_holding():
        net.check_running()
        if sum(1 for w in events_by_tile().values() if w == "mh-w1") < 2:
            return None
        tile = pending_tiles(queue, job).get("mh-w1")
        return (tile,) if tile is not None and tile not in queue.committed_tiles(job) else None

    def idle_ms(tile: int) -> int | None:
        """How long ago w1 last took or renewed the tile's lease (XPENDING's idle time); None if
        w1 does not hold that tile (a worker holds one tile at a time)."""
        w1 = "mh-w1"
        if pending_tiles(queue, job).get(w1) != tile:
            return None
        (idle,) = [p["time_since_delivered"] for p in pending(queue, job) if p["consumer"] == w1]
        return int(idle)

    held = None
    for _attempt in range(5):
        (tile,) = net.ctl(wait_for, w1_holding, 30, "w1 to hold a tile", diag, 0.005)
        net.link("w1", "down")
        time.sleep(0.2)  # anything w1 sent before the cut has arrived by now
        # if w1's commit got through just before the cut, the tile is not a held one: retry
        if tile not in net.ctl(queue.committed_tiles, job):
            t_idle, idle = time.monotonic(), net.ctl(idle_ms, tile)
            if idle is not None:
                held = tile
                break
        net.link("w1", "up")
    assert held is not None, f"never caught w1 mid-tile in 5 tries\n{net.ctl(diag)}"
    committed_at_cut = net.ctl(queue.committed_tiles, job)

    # w1 falls silent: its alive key expires (TTL 3 heartbeats) and, once the lease has run out,
    # w2 takes the held tile and commits it.
    net.ctl(wait_for, lambda: "mh-w1" not in alive(), 5, "w1's heartbeat to expire", diag)

    def taken_over():
        net.check_running()
        return events_by_tile().get(held) == "mh-w2"

    net.ctl(wait_for, taken_over, 45, f"w2 to commit tile {held} that w1 held", diag)
    moved_s = time.monotonic() - t_idle
    # w1 cannot renew any more, so the lease runs out LEASE_MS after its last renewal, which was
    # `idle` ms before t_idle; a reclaim needs an idle time of LEASE_MS (1 ms: XPENDING's unit)
    earliest = (LEASE_MS - idle - 1) / 1000
    assert moved_s >= earliest, (
        f"tile {held} moved {moved_s:.3f} s after its lease was {idle} ms idle: before the lease "
        f"of {LEASE_MS} ms ran out"
    )
    during = net.ctl(events_by_tile)
    by_w1_during = {t for t, w in during.items() if w == "mh-w1" and t not in committed_at_cut}
    assert not by_w1_during, f"w1 committed {by_w1_during} with its cable pulled\n{net.ctl(diag)}"

    # -- plug it back: w1 rejoins; its late result for the held tile must not count ------------
    net.link("w1", "up")
    t_back = time.monotonic()
    net.ctl(wait_for, lambda: "mh-w1" in alive(), 30, "w1's heartbeat to come back", diag)
    back_s = time.monotonic() - t_back

    # -- the job completes once; the image is the local render's, bit for bit -----------------
    rec = net.ctl(finished, job)
    assert rec["tiles_done"] == total
    net.ctl(assert_exactly_once, queue, [job], diag=diag)
    workers_of = net.ctl(events_by_tile)
    assert workers_of[held] == "mh-w2"
    assert "mh-w1" in workers_of.values(), "w1 committed no tile at all"
    exr_bytes = image(job, SCENE, TILE)

    # -- with its link back, w1 is a full member again: with w2 paused (SIGSTOP; it holds no
    # tile, job 1 is done), w1 renders the whole of a second job. w1 handles one tile at a time,
    # so by its first commit of job 2 it is done with the held tile, whatever became of its late
    # result: the exactly-once check over both jobs then covers that result too.
    w2 = net.procs["w2"]
    os.kill(w2.pid, signal.SIGSTOP)
    try:
        job2, total2 = net.ctl(submit, AFTER, AFTER_TILE)
        net.ctl(finished, job2)
    finally:
        os.kill(w2.pid, signal.SIGCONT)
    net.ctl(assert_exactly_once, queue, [job, job2], diag=diag)
    workers_of2 = {int(f["tile"]): f["worker"] for _, f in net.ctl(tile_events, queue, job2)}
    assert set(workers_of2.values()) == {"mh-w1"}, workers_of2
    assert net.ctl(events_by_tile) == workers_of, "job 1's tiles changed after it was done"
    exr_bytes += image(job2, AFTER, AFTER_TILE)
    net.ctl(wait_for, lambda: "mh-w2" in alive(), 30, "w2's heartbeat after SIGCONT", diag)

    # every byte crossed an interface: each host's eth0 carried its share of the tiles
    tile_bytes = TILE * TILE * 3 * 4
    n_w1 = sum(1 for w in workers_of.values() if w == "mh-w1")
    n_w2 = sum(1 for w in workers_of.values() if w == "mh-w2")
    seen = {h: net.counters(h) for h in HOSTS}
    assert seen["w1"]["tx"] >= n_w1 * tile_bytes, seen
    assert seen["w2"]["tx"] >= n_w2 * tile_bytes, seen
    assert seen["redis"]["rx"] >= total * tile_bytes, seen  # the tiles went in ...
    assert seen["api"]["rx"] >= total * tile_bytes, seen  # ... and out to the assembler
    assert seen["ctl"]["rx"] >= exr_bytes, seen

    net.ctl(http.close)
    log_w1 = net.log("w1")
    fates = [k for k, rx in LATE_FATES.items() if re.search(rx.format(job=job, tile=held), log_w1)]
    print(
        f"multihost: job 1 {total} tiles (w1 {n_w1}, w2 {n_w2}); tile {held} cut from w1 "
        f"({idle} ms into its lease) and committed by w2 {moved_s:.2f} s later; w1 back "
        f"{back_s:.1f} s after the link, its late result: {', '.join(fates) or 'no log line'}; "
        f"job 2 {total2} tiles, all by w1; {time.monotonic() - t_start:.1f} s from the first "
        f"namespace; bytes {seen}"
    )
