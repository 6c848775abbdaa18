"""The farm's Redis protocol: every key, every message, every state change. Nothing else in the
project talks to these keys directly.

The keys are named in worker/keys.py.

Delivery is at least once (a stream entry is pending on one consumer until acknowledged, and is
reclaimed by another with XAUTOCLAIM once idle past the lease); results are exactly once: the
commit script checks, atomically, that the job and revision are live, that the committing
consumer still owns the entry (XACK would not check), and that the tile is not already committed,
before it stores the pixels, counts them and acknowledges. A worker keeps its lease by resetting
its entry's idle time (renew, which first checks ownership). Nothing crosses Redis as pickle.
The state changes are the Lua scripts in worker/lua/; the constants they share (the group, the
caps) are defined here and passed in with every call, never written in the Lua.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from enum import StrEnum
from importlib import resources

import msgpack
import redis

from tracer.tiles import tile_grid

from .farm_reads import FarmReads
from .keys import (
    ALL_JOBS,
    GROUP,
    K_ACTIVE,
    K_ASSEMBLE,
    K_DEAD,
    K_EVENTS,
    K_FINISHED,
    K_JOBS,
    K_STATS,
    K_WAKE,
    K_WORKERS,
    k_alive,
    k_blocked,
    k_cost,
    k_done,
    k_errors,
    k_events,
    k_fails,
    k_job,
    k_owner_jobs,
    k_owner_live,
    k_pixels,
    k_prepass,
    k_scan,
    k_scene,
    k_scene_jobs,
    k_seen,
    k_settled,
    k_spp,
    k_state,
    k_tile_log,
    k_tiles,
    k_worker,
    new_job_id,
)
from .schedule import Schedule

EVENTS_MAXLEN = 10_000  # the events streams' approximate cap (XADD MAXLEN ~), per job and farm
WAKE_MAXLEN = 100  # rf:assemble:wake's cap (LTRIM)
CONSTANTS = (GROUP, EVENTS_MAXLEN, WAKE_MAXLEN)  # the head of every script's ARGV (lua/lib.lua)
LEASE_MS = 30_000  # a tile idle this long is taken by another worker (XAUTOCLAIM min-idle)
HEARTBEAT_S = 2.0  # a worker's heartbeat and lease-renewal period
ALIVE_BEATS = 3  # a worker's alive key lasts this many heartbeat periods
MAX_DELIVERIES = 5  # a tile delivered more often goes to the dead-letter stream
BLOCK_AFTER = 3  # a worker on whom this many of a job's tiles raised is kept off the job
RECONCILE_BATCH = 5_000  # the most stream entries + tile indices one reconcile call looks at
SCAN_COUNT = 1_000  # HSCAN/SSCAN's COUNT: per-job reads in bounded steps
CREATE_BATCH = 10_000  # tiles queued per round trip by create_job
SCENE_GRACE_MS = 60_000  # a scene no job uses expires this long after (a submit may reuse it)
# a Queue's connection pool: redis-py 8 caps one at 100 by default, and `rayfarm worker --procs
# N` shares its pool among N workers that hold up to 2 each (the idle wait blocks one)
MAX_CONNECTIONS = 10_000
TILE_SECONDS_BUCKETS = (0.01, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0)
# a done job's seconds from submission to done (rf:stats job_s:<le>, finish.lua)
JOB_SECONDS_BUCKETS = (1.0, 5.0, 10.0, 30.0, 60.0, 300.0, 600.0, 1800.0, 3600.0, 7200.0, 21600.0)


class Status(StrEnum):
    QUEUED = "queued"
    RENDERING = "rendering"
    DONE = "done"
    FAILED = "failed"
    CANCELLED = "cancelled"
    PAUSED = "paused"  # workers take none of its tiles (POST /jobs/{id}/pause)


LIVE = (Status.QUEUED, Status.RENDERING, Status.PAUSED)  # not finished: its tiles may commit
FINISHED = (Status.DONE, Status.FAILED, Status.CANCELLED)

JOB_FIELDS = (
    "id name status tiles_total tiles_done created_at started_at finished_at error scene "
    "width height tile_size priority revision rays worker_seconds spp max_depth owner "
    "progressive pass passes finishing probe adaptive max_spp prepass"
).split()
JOB_INTS = (
    "tiles_total tiles_done width height tile_size priority revision rays spp max_depth "
    "progressive finishing adaptive max_spp"
).split()
# the cost model's fields (worker/schedule.py, service/views.py's ETA), floats
COST_FIELDS = ("cost_total", "cost_done", "pass_seconds", "pass_next", "pass_started_at",
               "prepass_s")  # fmt: skip
TILE_FIELDS = ("job", "rev", "tile", "x0", "y0", "x1", "y1", "scene", "pass", "prog", "pre")
PROBE = -1  # the tile index of a job's cost probe (worker/schedule.py)


# -- scripts (atomic state changes) --------------------------------------------------------------
# worker/lua/{name}.lua, each after lua/lib.lua (owner, status_event, wake_assembler), which
# takes CONSTANTS from the head of ARGV; each script names its KEYS and its own arguments.
_LUA = resources.files(__package__) / "lua"
_LIB = (_LUA / "lib.lua").read_text(encoding="utf-8")
_NAMES = (
    "commit renew start finish reconcile deadletter repair delete queue_tiles "
    "pause resume patch retry tilefail next_pass probe"
).split()
_SCRIPTS = {name: _LIB + (_LUA / f"{name}.lua").read_text(encoding="utf-8") for name in _NAMES}


@dataclass(frozen=True)
class Tile:
    """One tile message, as a worker received it."""

    job: str
    rev: int
    tile: int
    x0: int
    y0: int
    x1: int
    y1: int
    scene: str
    entry: str  # stream entry id
    deliveries: int = 1
    pass_no: int = 1  # the pass it renders (a progressive job's; 0: the cost probe)
    progressive: bool = False  # a progressive job's: it carries its state from pass to pass
    prepass: str = ""  # the digest of its job's prepass results ("": the scene needs none)

    @property
    def rect(self) -> tuple[int, int, int, int]:
        return (self.x0, self.y0, self.x1, self.y1)

    @classmethod
    def from_entry(cls, entry: str, fields: dict, deliveries: int = 1) -> Tile:
        f = {_s(k): _s(v) for k, v in fields.items()}
        return cls(
            f["job"], int(f["rev"]), int(f["tile"]), int(f["x0"]), int(f["y0"]), int(f["x1"]),
            int(f["y1"]), f["scene"], _s(entry), deliveries, int(f.get("pass") or 1),
            f.get("prog") == "1", f.get("pre", ""),
        )  # fmt: skip


def _s(x) -> str:
    return x.decode() if isinstance(x, bytes) else str(x)


def now_s() -> float:
    return time.time()


class Script:
    """A registered Lua script; every call passes CONSTANTS ahead of its own arguments."""

    def __init__(self, client: redis.Redis, name: str):
        self._script = client.register_script(_SCRIPTS[name])

    def __call__(self, keys: list, args: list):
        return self._script(keys=keys, args=[*CONSTANTS, *args])


class Queue(FarmReads, Schedule):
    """All of the farm's Redis operations. One instance per process (thread-safe: redis-py's
    client is a connection pool)."""

    def __init__(self, client: redis.Redis, scene_grace_ms: int = SCENE_GRACE_MS):
        self.r = client
        self.scene_grace_ms = scene_grace_ms
        self._repair = Script(client, "repair")
        self._delete = Script(client, "delete")
        self._queue_tiles = Script(client, "queue_tiles")
        self._commit = Script(client, "commit")
        self._renew = Script(client, "renew")
        self._start = Script(client, "start")
        self._finish = Script(client, "finish")
        self._reconcile = Script(client, "reconcile")
        self._deadletter = Script(client, "deadletter")
        self._tilefail = Script(client, "tilefail")
        self._next_pass = Script(client, "next_pass")
        self._probe = Script(client, "probe")
        self._started: set[str] = set()  # jobs whose start.lua this instance ran (take_new)

    @classmethod
    def from_url(cls, url: str, socket_timeout: float | None = None) -> Queue:
        """A Queue on its own connection pool. Workers pass a socket timeout: with its link
        cut, a worker must notice (and retry) instead of blocking until TCP gives up."""
        return cls(redis.Redis.from_url(
            url, health_check_interval=30, socket_timeout=socket_timeout,
            socket_connect_timeout=5, socket_keepalive=True, max_connections=MAX_CONNECTIONS,
        ))  # fmt: skip

    # -- jobs -----------------------------------------------------------------------------------
    def put_scene(self, scene_hash: str, doc_json: str, assets: dict[str, bytes]) -> None:
        blob = msgpack.packb({"doc": doc_json, "assets": assets}, use_bin_type=True)
        self.r.set(k_scene(scene_hash), blob, nx=True)

    def get_scene(self, scene_hash: str) -> tuple[str, dict[str, bytes]]:
        blob = self.r.get(k_scene(scene_hash))
        if blob is None:
            raise KeyError(f"scene {scene_hash} is not in Redis")
        data = msgpack.unpackb(blob, raw=False)
        return data["doc"], data["assets"]

    def create_job(
        self,
        scene_hash: str,
        width: int,
        height: int,
        tile_size: int,
        *,
        name: str = "",
        priority: int = 0,
        spp: int = 1,
        max_depth: int = 0,
        owner: str = "",
        job_id: str | None = None,
        passes: int = 0,
        probe: bool = False,
        adaptive: bool = False,
        max_spp: int = 0,
        prepass: bool = False,
    ) -> str:
        """Queue every tile of a new job; the scene must be stored. The tiles go in batches of
        CREATE_BATCH (no one transaction holds Redis for a huge job), then the record and the
        listings at once (MULTI/EXEC): no worker or listing sees the job before it is whole.
        `passes` > 0 makes it progressive (tracer/progressive.py: its first pass now, each later
        one queued by the assembler). `probe`: one task measures the tiles' costs first, and
        queues them most expensive first (worker/schedule.py); else they go in row order.
        `prepass`: the scene needs per-job data first (its radiosity solution): that task too."""
        job = job_id or new_job_id()
        rects = tile_grid(width, height, tile_size)
        created = now_s()
        probe = prepass or (probe and not passes and len(rects) > 1)
        record = {
            "id": job, "name": name, "status": Status.QUEUED.value, "tiles_total": len(rects),
            "tiles_done": 0, "created_at": repr(created), "started_at": "", "finished_at": "",
            "error": "", "scene": scene_hash, "width": width, "height": height,
            "tile_size": tile_size, "priority": priority, "revision": 1, "rays": 0,
            "worker_seconds": 0, "spp": spp, "max_depth": max_depth, "owner": owner,
            "progressive": int(passes > 0), "pass": 0 if passes else 1, "passes": passes or 1,
            "finishing": 0, "probe": "pending" if probe else "", "adaptive": int(adaptive),
            "pass_started_at": "", "max_spp": max_spp or spp,
        }  # fmt: skip
        self.r.xgroup_create(k_tiles(job), GROUP, id="0", mkstream=True)
        if probe:
            self._queue_tiles(keys=[k_tiles(job), k_job(job), K_EVENTS], args=[
                job, 1, scene_hash, width, height, tile_size, 0, 0, 0, str(PROBE)])  # fmt: skip
        for a in range(0, 0 if probe else len(rects), CREATE_BATCH):
            tiles = ",".join(map(str, range(a, min(a + CREATE_BATCH, len(rects)))))
            args = [job, 1, scene_hash, width, height, tile_size, 1, int(passes > 0), 0, tiles]
            self._queue_tiles(keys=[k_tiles(job), k_job(job), K_EVENTS], args=args)
        p = self.r.pipeline(transaction=True)
        p.hset(k_job(job), mapping=record)
        p.zadd(K_JOBS, {job: int(created * 1000)})
        if owner:
            p.zadd(k_owner_jobs(owner), {job: int(created * 1000)})
            p.sadd(k_owner_live(owner), job)
        p.sadd(k_scene_jobs(scene_hash), job)
        p.persist(k_scene(scene_hash))  # kept again if its last job was just deleted
        p.zadd(K_ACTIVE, {job: priority})
        p.hincrby(K_STATS, "jobs_submitted", 1)
        p.xadd(k_events(job), {"type": "status", "status": "queued", "error": ""},
               maxlen=EVENTS_MAXLEN, approximate=True)  # fmt: skip
        p.xadd(K_EVENTS, {"type": "status", "job": job, "status": "queued"},
               maxlen=EVENTS_MAXLEN, approximate=True)  # fmt: skip
        p.execute()
        return job

    def job(self, job: str) -> dict | None:
        """The job record with typed values, or None."""
        raw = self.r.hgetall(k_job(job))
        if not raw:
            return None
        f = {_s(k): _s(v) for k, v in raw.items()}
        out: dict = {k: f.get(k, "") for k in JOB_FIELDS}
        for k in JOB_INTS:
            out[k] = int(f.get(k) or 0)
        out["pass"] = int(f.get("pass") or 1)  # a job from before passes: one, done or not
        out["passes"] = int(f.get("passes") or 1)
        for k in COST_FIELDS:
            out[k] = float(f.get(k) or 0.0)
        out["worker_seconds"] = float(f.get("worker_seconds") or 0.0)
        for k in ("created_at", "started_at", "finished_at"):
            out[k] = float(f[k]) if f.get(k) else None
        return out

    def job_ids(self, offset: int = 0, limit: int = 100, owner: str | None = None) -> list[str]:
        """Newest first: the farm's jobs, or one owner's."""
        key = K_JOBS if owner is None else k_owner_jobs(owner)
        return [_s(j) for j in self.r.zrevrange(key, offset, offset + limit - 1)]

    def job_owner(self, job: str) -> str | None:
        """The job's owner ("" for a job from before tokens), None if there is no such job."""
        owner = self.r.hget(k_job(job), "owner")
        return _s(owner) if owner is not None else (None if not self.r.exists(k_job(job)) else "")

    def live_jobs_of(self, owner: str) -> int:
        """How many of the owner's jobs are queued or rendering; forgets the others."""
        jobs = [_s(j) for j in self.r.smembers(k_owner_live(owner))]
        p = self.r.pipeline(transaction=False)
        for j in jobs:
            p.hget(k_job(j), "status")
        gone = [j for j, st in zip(jobs, p.execute() if jobs else [], strict=True)
                if st is None or _s(st) not in LIVE]  # fmt: skip
        if gone:
            self.r.srem(k_owner_live(owner), *gone)
        return len(jobs) - len(gone)

    def live_job_count(self) -> int:
        """Live jobs of the farm (every owner's)."""
        return int(self.r.zcard(K_ACTIVE))

    def cancel(self, job: str) -> str:
        """Cancel a live job: its queued tiles are dropped, running ones will be discarded.
        Returns the job's status afterwards."""
        return _s(self._finish_job(job, Status.CANCELLED, ""))

    def fail(self, job: str, error: str) -> str:
        return _s(self._finish_job(job, Status.FAILED, error))

    def mark_done(self, job: str) -> str:
        return _s(self._finish_job(job, Status.DONE, ""))

    def _finish_job(self, job: str, status: Status, error: str):
        return self._finish(
            keys=[
                k_job(job),
                k_tiles(job),
                k_events(job),
                K_EVENTS,
                K_ACTIVE,
                K_ASSEMBLE,
                K_FINISHED,
                K_STATS,
            ],
            args=[job, status.value, repr(now_s()), error, *map(str, JOB_SECONDS_BUCKETS)],
        )

    def delete(self, job: str) -> bool:
        """Remove a finished job and all its data, and its scene once no job uses it (after
        scene_grace_ms). False if it is still live or unknown."""
        scene, owner = (_s(x or "") for x in self.r.hmget(k_job(job), ["scene", "owner"]))
        keys = [k_job(job), k_tiles(job), k_done(job), k_pixels(job), k_events(job), k_scan(job),
                k_seen(job), K_JOBS, K_FINISHED, k_scene(scene), k_scene_jobs(scene),
                k_owner_jobs(owner), k_owner_live(owner), k_tile_log(job),
                k_errors(job), k_fails(job), k_blocked(job), k_state(job), k_spp(job),
                k_settled(job), k_cost(job), k_prepass(job)]  # fmt: skip
        return bool(self._delete(keys=keys, args=[job, self.scene_grace_ms]))

    # -- workers: taking, renewing, committing ---------------------------------------------------
    def active_jobs(self, limit: int = 64) -> list[str]:
        """Live jobs, highest priority first, then oldest first."""
        items = self.r.zrevrange(K_ACTIVE, 0, limit - 1, withscores=True)
        if not items:
            return []
        ids = [_s(j) for j, _ in items]
        created = self.r.zmscore(K_JOBS, ids)
        order = sorted(range(len(ids)), key=lambda i: (-items[i][1], created[i] or 0.0))
        return [ids[i] for i in order]

    def take_new(self, consumer: str, jobs: list[str]) -> Tile | None:
        """The next never-delivered tile of the first job that has one."""
        for job in jobs:
            try:
                res = self.r.xreadgroup(GROUP, consumer, {k_tiles(job): ">"}, count=1)
            except redis.ResponseError:  # the job's stream is gone (cancelled, failed)
                continue
            for _stream, entries in res or []:
                for entry, fields in entries:
                    if job not in self._started:  # started: only a commit may flip it again
                        self._start(keys=[k_job(job), k_events(job), K_EVENTS],
                                    args=[job, repr(now_s())])  # fmt: skip
                        self._started = set() if len(self._started) > 9999 else self._started
                        self._started.add(job)
                    return Tile.from_entry(entry, fields)
        return None

    def take_expired(self, consumer: str, jobs: list[str], lease_ms: int) -> Tile | None:
        """A tile whose lease ran out (its worker died or stalled), claimed by us."""
        for job in jobs:
            cursor = "0-0"
            for _ in range(1000):  # XAUTOCLAIM scans 10 × COUNT pending entries per call
                try:
                    res = self.r.xautoclaim(k_tiles(job), GROUP, consumer, lease_ms, cursor,
                                            count=1)  # fmt: skip
                except redis.ResponseError:
                    break
                cursor, entries = _s(res[0]), res[1]
                for entry, fields in entries:
                    if entry is None or fields is None:  # deleted while pending (6.2)
                        continue
                    info = self.r.xpending_range(k_tiles(job), GROUP, entry, entry, 1)
                    deliveries = int(info[0]["times_delivered"]) if info else 1
                    return Tile.from_entry(entry, fields, deliveries)
                if cursor == "0-0":
                    break
        return None

    def tile_live(self, tile: Tile) -> bool:
        """Whether the tile's job is still live at the tile's revision (not cancelled, failed,
        deleted or re-run): a worker rendering it stops when not."""
        status, rev = self.r.hmget(k_job(tile.job), "status", "revision")
        return status is not None and _s(status) in LIVE and _s(rev or "") == str(tile.rev)

    def renew(self, tile: Tile, consumer: str) -> bool:
        """Reset our lease on the tile; False when it is no longer ours."""
        return bool(self._renew(keys=[k_tiles(tile.job)], args=[tile.entry, consumer]))

    def commit(self, tile: Tile, consumer: str, pixels: bytes, rays: int, seconds: float,
               state: bytes = b"", spp: bytes = b"", next_cost: float = 0.0) -> str:  # fmt: skip
        """Store a rendered tile exactly once. Returns committed, duplicate, lost, stale or gone:
        only `committed` counted anything. A progressive job's tile also gives its state for
        the next pass (b"": settled), samples per pixel and the next pass's predicted seconds
        (worker/pixels.py's codecs)."""
        bucket = next((str(b) for b in TILE_SECONDS_BUCKETS if seconds <= b), "+Inf")
        return _s(
            self._commit(
                keys=[
                    k_job(tile.job),
                    k_done(tile.job),
                    k_pixels(tile.job),
                    k_tiles(tile.job),
                    k_events(tile.job),
                    K_EVENTS,
                    K_STATS,
                    K_ASSEMBLE,
                    K_ACTIVE,
                    K_WAKE,
                    k_tile_log(tile.job),
                    k_state(tile.job),
                    k_spp(tile.job),
                    k_settled(tile.job),
                    k_cost(tile.job),
                ],
                args=[
                    tile.job,
                    tile.rev,
                    tile.tile,
                    tile.entry,
                    consumer,
                    pixels,
                    rays,
                    repr(float(seconds)),
                    json.dumps(tile.rect),
                    repr(now_s()),
                    bucket,
                    tile.pass_no,
                    state,
                    spp,
                    repr(float(next_cost)),
                ],
            )  # fmt: skip
        )

    def dead_letter(self, tile: Tile, consumer: str, error: str) -> None:
        """Give up on a tile: record it, fail its job (the other jobs go on)."""
        self._deadletter(
            keys=[k_job(tile.job), k_tiles(tile.job), k_events(tile.job), K_EVENTS, K_ACTIVE,
                  K_ASSEMBLE, K_DEAD, K_STATS, K_FINISHED, k_errors(tile.job)],
            args=[tile.job, tile.entry, tile.tile, tile.deliveries, consumer, repr(now_s()),
                  error],
        )  # fmt: skip

    def tile_failed(self, tile: Tile, consumer: str, error: str, lease_ms: int,
                    max_deliveries: int = MAX_DELIVERIES) -> str:  # fmt: skip
        """A tile's render raised on this worker: 'released' (another worker will take it),
        'blocked' (released, and this worker is now kept off the job), or 'dead' (delivered
        max_deliveries times, or every live worker is kept off the job: dead-lettered, the job
        failed)."""
        keys = [k_tiles(tile.job), k_errors(tile.job), k_fails(tile.job), k_blocked(tile.job)]
        args = [tile.entry, tile.tile, consumer, tile.deliveries, error, BLOCK_AFTER,
                max_deliveries, lease_ms]  # fmt: skip
        outcome = _s(self._tilefail(keys=keys, args=args))
        if outcome == "blocked" and not self.unblocked_workers(tile.job):
            error = f"every live worker failed tiles of this job; the last: {error}"
            outcome = "dead"
        if outcome == "dead":
            self.dead_letter(tile, consumer, error)
        return outcome

    def blocked_workers(self, job: str) -> list[str]:
        return sorted(_s(w) for w in self.r.smembers(k_blocked(job)))

    def unblocked_workers(self, job: str) -> list[str]:
        """The live workers not kept off the job."""
        blocked = set(self.blocked_workers(job))
        return [w["id"] for w in self.workers(since_s=600) if w["alive"] and w["id"] not in blocked]

    def blocked_on(self, consumer: str, jobs: list[str]) -> set[str]:
        """Which of the jobs keep this worker off (one round trip)."""
        if not jobs:
            return set()
        p = self.r.pipeline(transaction=False)
        for j in jobs:
            p.sismember(k_blocked(j), consumer)
        return {j for j, hit in zip(jobs, p.execute(), strict=True) if hit}

    # -- the service's side: reconciling and assembling -----------------------------------------
    def reconcile(self, job: str, batch: int = RECONCILE_BATCH) -> int:
        """Re-queue tiles neither committed nor queued; hand complete jobs to the assembler.
        Looks at no more than `batch` tiles: a huge job's pass goes on at the next call."""
        return self.reconcile_step(job, batch)[0]

    def reconcile_step(self, job: str, batch: int = RECONCILE_BATCH) -> tuple[int, int]:
        """reconcile's (tiles re-queued, stream entries and tile indices examined)."""
        keys = [k_job(job), k_done(job), k_tiles(job), K_ASSEMBLE, K_WAKE, k_scan(job),
                k_seen(job)]  # fmt: skip
        added, examined = self._reconcile(keys=keys, args=[job, batch])
        return int(added), int(examined)

    def uncommit_missing(self, job: str, tiles: list[int]) -> int:
        """Un-commit the given tiles of a live job whose pixels are not stored (the job is live
        and incomplete again; reconcile re-queues them). Returns how many were."""
        keys = [k_job(job), k_done(job), k_pixels(job), K_ASSEMBLE, K_ACTIVE]
        return sum(int(self._repair(keys=keys, args=[job, *tiles[a : a + SCAN_COUNT]]))
                   for a in range(0, len(tiles), SCAN_COUNT))  # fmt: skip

    def reconcile_all(self) -> int:
        return sum(self.reconcile(j) for j in self.active_jobs(limit=ALL_JOBS))

    def to_assemble(self) -> list[str]:
        return [_s(j) for j in self.r.smembers(K_ASSEMBLE)]

    def wait_assemble(self, timeout_s: float) -> bool:
        """Block until a job joins rf:assemble (True) or timeout_s passes (False); clears the
        other wake-ups, since the caller then reads the whole set."""
        woke = self.r.blpop([K_WAKE], timeout=timeout_s) is not None
        if woke:
            self.r.delete(K_WAKE)
        return woke

    def wait_farm_event(self, last_id: str, timeout_s: float) -> str:
        """Block until a farm-wide event after last_id (a job queued, say) or timeout_s; returns
        the newest event id seen. Idle workers wait here instead of sleeping."""
        res = self.r.xread({K_EVENTS: last_id}, count=100, block=max(1, int(timeout_s * 1000)))
        for _, entries in res or []:
            if entries:
                last_id = _s(entries[-1][0])
        return last_id

    def tile_pixels(self, job: str) -> dict[int, bytes]:
        """Every stored tile, read in HSCAN steps (no one command copies a huge job's hash)."""
        return {int(k): v for k, v in self.r.hscan_iter(k_pixels(job), count=SCAN_COUNT)}

    def some_tile_pixels(self, job: str, tiles: list[int]) -> list[bytes | None]:
        """The stored pixels of these tiles (None where there are none), in one HMGET: a big
        job's pixels read a batch at a time, never all at once (the previews)."""
        return self.r.hmget(k_pixels(job), tiles) if tiles else []

    def committed_tiles(self, job: str) -> set[int]:
        return {int(t) for t in self.r.sscan_iter(k_done(job), count=SCAN_COUNT)}

    # -- heartbeats -----------------------------------------------------------------------------
    def heartbeat(self, worker: str, info: dict, ttl_s: float) -> bool:
        """Write the worker's record and alive key; True once it was asked to drain."""
        now = now_s()
        p = self.r.pipeline(transaction=False)
        p.hset(k_worker(worker), mapping={**info, "heartbeat": repr(now)})
        p.set(k_alive(worker), "1", px=int(ttl_s * 1000))
        p.zadd(K_WORKERS, {worker: int(now * 1000)})
        p.hget(k_worker(worker), "drain")
        return p.execute()[-1] is not None

    def workers(self, since_s: float = 3600.0) -> list[dict]:
        """Workers seen in the last `since_s` seconds, each with `alive` from its TTL key."""
        cutoff = int((now_s() - since_s) * 1000)
        ids = [_s(w) for w in self.r.zrangebyscore(K_WORKERS, cutoff, "+inf")]
        out = []
        for w in ids:
            info = {_s(k): _s(v) for k, v in self.r.hgetall(k_worker(w)).items()}
            info["id"] = w
            info["alive"] = bool(self.r.exists(k_alive(w)))
            out.append(info)
        return out

    def worker_gone(self, worker: str, info: dict | None = None) -> None:
        """A worker that exits cleanly says so at once instead of waiting for its TTL, with its
        final counts."""
        self.r.delete(k_alive(worker))
        self.r.hset(k_worker(worker), mapping={**(info or {}), "current": "",
                                               "exited_at": repr(now_s())})  # fmt: skip

    def ping(self) -> bool:
        return bool(self.r.ping())
