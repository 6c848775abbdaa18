"""The farm's Redis protocol: every key, every message, every state change. Nothing else in the
project talks to these keys directly.

Keys (prefix `rf:`; job ids are 12 hex characters, scene ids are sha256 hex):

    rf:jobs                ZSET    job id → created_at (epoch ms); listings are newest first
    rf:active              ZSET    job id → priority; jobs whose tiles workers take (higher first,
                                   then older first)
    rf:job:{id}            HASH    the job record, fields JOB_FIELDS (strings in Redis)
    rf:job:{id}:tiles      STREAM  the job's outstanding tiles, consumer group "workers";
                                   entry = TILE_FIELDS (plain strings). Entries are deleted when
                                   committed, never trimmed (trimming would drop pending ones).
    rf:job:{id}:done       SET     committed tile indices: first writer wins
    rf:job:{id}:pixels     HASH    tile index → raw little-endian float32 RGB, row-major (h, w, 3)
    rf:job:{id}:events     STREAM  the job's events for SSE (type=tile|status), capped ~10,000
    rf:scene:{hash}        STRING  msgpack {"doc": scene JSON text, "assets": {path: bytes}},
                                   written once per content hash (SET NX), shared by jobs
    rf:assemble            SET     jobs whose tiles are all committed, for the assembler
    rf:assemble:wake       LIST    job ids pushed (capped at 100) when a job joins rf:assemble:
                                   the assembler blocks on it (BLPOP) instead of polling
    rf:dead                STREAM  dead letters: job, tile, deliveries, consumer, error
    rf:events              STREAM  farm-wide events (job status changes), capped ~10,000
    rf:workers             ZSET    worker id → last heartbeat (epoch ms)
    rf:worker:{id}         HASH    host, pid, started_at, current, tiles_done, rays, busy_s
    rf:worker:{id}:alive   STRING  "1" with a TTL of 3 heartbeats: gone = the worker is dead
    rf:stats               HASH    farm counters: tiles_done, dead_letters, tile_s:<bucket>

Delivery is at least once (a stream entry is pending on one consumer until acknowledged, and is
reclaimed by another with XAUTOCLAIM once idle past the lease); results are exactly once: the
COMMIT script checks, atomically, that the job and revision are live, that the committing
consumer still owns the entry (XACK would not check), and that the tile is not already committed,
before it stores the pixels, counts them and acknowledges. A worker keeps its lease by resetting
its entry's idle time (RENEW, which first checks ownership). Nothing crosses Redis as pickle.
"""

from __future__ import annotations

import json
import secrets
import time
from dataclasses import dataclass
from enum import StrEnum

import msgpack
import redis

GROUP = "workers"
EVENTS_MAXLEN = 10_000
TILE_SECONDS_BUCKETS = (0.01, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0)


class Status(StrEnum):
    QUEUED = "queued"
    RENDERING = "rendering"
    DONE = "done"
    FAILED = "failed"
    CANCELLED = "cancelled"


LIVE = (Status.QUEUED, Status.RENDERING)
FINISHED = (Status.DONE, Status.FAILED, Status.CANCELLED)

JOB_FIELDS = (
    "id name status tiles_total tiles_done created_at started_at finished_at error scene "
    "width height tile_size priority revision rays worker_seconds spp max_depth"
).split()
TILE_FIELDS = ("job", "rev", "tile", "x0", "y0", "x1", "y1", "scene")


# -- key names -----------------------------------------------------------------------------------
def k_job(job: str) -> str:
    return f"rf:job:{job}"


def k_tiles(job: str) -> str:
    return f"rf:job:{job}:tiles"


def k_done(job: str) -> str:
    return f"rf:job:{job}:done"


def k_pixels(job: str) -> str:
    return f"rf:job:{job}:pixels"


def k_events(job: str) -> str:
    return f"rf:job:{job}:events"


def k_scene(scene: str) -> str:
    return f"rf:scene:{scene}"


def k_worker(worker: str) -> str:
    return f"rf:worker:{worker}"


def k_alive(worker: str) -> str:
    return f"rf:worker:{worker}:alive"


K_JOBS, K_ACTIVE, K_ASSEMBLE, K_DEAD = "rf:jobs", "rf:active", "rf:assemble", "rf:dead"
K_WAKE = "rf:assemble:wake"
K_EVENTS, K_WORKERS, K_STATS = "rf:events", "rf:workers", "rf:stats"


# -- scripts (atomic state changes) --------------------------------------------------------------
_LIB = """
local function owner(stream, id)
  local ok, p = pcall(redis.call, 'XPENDING', stream, 'workers', id, id, 1)
  if not ok or #p == 0 then return false end
  return p[1][2]
end
local function status_event(job_key, events, farm_events, job, status, now, err)
  redis.call('HSET', job_key, 'status', status)
  if status == 'rendering' then redis.call('HSET', job_key, 'started_at', now) end
  if status == 'done' or status == 'failed' or status == 'cancelled' then
    redis.call('HSET', job_key, 'finished_at', now)
  end
  redis.call('XADD', events, 'MAXLEN', '~', 10000, '*', 'type', 'status', 'status', status,
             'error', err or '')
  redis.call('XADD', farm_events, 'MAXLEN', '~', 10000, '*', 'type', 'status', 'job', job,
             'status', status)
end
"""

# KEYS: job, done, pixels, tiles, events, farm events, stats, assemble, active, wake
# ARGV: job, rev, tile, entry, consumer, pixels, rays, seconds, rect, now, bucket
_COMMIT = (
    _LIB
    + """
local status = redis.call('HGET', KEYS[1], 'status')
if not status then return 'gone' end
local rev = redis.call('HGET', KEYS[1], 'revision')
if (status ~= 'queued' and status ~= 'rendering') or rev ~= ARGV[2] then
  pcall(redis.call, 'XACK', KEYS[4], 'workers', ARGV[4])
  return 'stale'
end
if owner(KEYS[4], ARGV[4]) ~= ARGV[5] then return 'lost' end
redis.call('XACK', KEYS[4], 'workers', ARGV[4])
redis.call('XDEL', KEYS[4], ARGV[4])
if redis.call('SADD', KEYS[2], ARGV[3]) == 0 then return 'duplicate' end
redis.call('HSET', KEYS[3], ARGV[3], ARGV[6])
local done = redis.call('HINCRBY', KEYS[1], 'tiles_done', 1)
redis.call('HINCRBY', KEYS[1], 'rays', ARGV[7])
redis.call('HINCRBYFLOAT', KEYS[1], 'worker_seconds', ARGV[8])
redis.call('HINCRBY', KEYS[7], 'tiles_done', 1)
redis.call('HINCRBY', KEYS[7], 'rays', ARGV[7])
redis.call('HINCRBYFLOAT', KEYS[7], 'tile_s_sum', ARGV[8])
redis.call('HINCRBY', KEYS[7], 'tile_s:' .. ARGV[11], 1)
if status == 'queued' then
  status_event(KEYS[1], KEYS[5], KEYS[6], ARGV[1], 'rendering', ARGV[10])
end
redis.call('XADD', KEYS[5], 'MAXLEN', '~', 10000, '*', 'type', 'tile', 'tile', ARGV[3],
           'rect', ARGV[9], 'worker', ARGV[5], 'tiles_done', done)
if done >= tonumber(redis.call('HGET', KEYS[1], 'tiles_total')) then
  redis.call('SADD', KEYS[8], ARGV[1])
  redis.call('ZREM', KEYS[9], ARGV[1])
  redis.call('LPUSH', KEYS[10], ARGV[1])
  redis.call('LTRIM', KEYS[10], 0, 99)
end
return 'committed'
"""
)

# KEYS: tiles  ARGV: entry, consumer
_RENEW = (
    _LIB
    + """
if owner(KEYS[1], ARGV[1]) ~= ARGV[2] then return 0 end
redis.call('XCLAIM', KEYS[1], 'workers', ARGV[2], 0, ARGV[1], 'JUSTID')
return 1
"""
)

# KEYS: job, events, farm events  ARGV: job, now
_START = (
    _LIB
    + """
if redis.call('HGET', KEYS[1], 'status') == 'queued' then
  status_event(KEYS[1], KEYS[2], KEYS[3], ARGV[1], 'rendering', ARGV[2])
end
return 1
"""
)

# KEYS: job, tiles, events, farm events, active, assemble  ARGV: job, new status, now, error
_FINISH = (
    _LIB
    + """
local status = redis.call('HGET', KEYS[1], 'status')
if status ~= 'queued' and status ~= 'rendering' then return status or 'gone' end
status_event(KEYS[1], KEYS[3], KEYS[4], ARGV[1], ARGV[2], ARGV[3], ARGV[4])
if ARGV[4] ~= '' then redis.call('HSET', KEYS[1], 'error', ARGV[4]) end
redis.call('ZREM', KEYS[5], ARGV[1])
redis.call('SREM', KEYS[6], ARGV[1])
if ARGV[2] ~= 'done' then redis.call('DEL', KEYS[2]) end
return ARGV[2]
"""
)

# KEYS: job, done, tiles, assemble, wake  ARGV: job
# Re-queues tiles that are neither committed nor in the stream (e.g. lost with Redis's last
# second of AOF), and hands complete jobs to the assembler. Returns the number re-queued.
_RECONCILE = """
local status = redis.call('HGET', KEYS[1], 'status')
if status ~= 'queued' and status ~= 'rendering' then return 0 end
local total = tonumber(redis.call('HGET', KEYS[1], 'tiles_total'))
local rev = redis.call('HGET', KEYS[1], 'revision')
local width = tonumber(redis.call('HGET', KEYS[1], 'width'))
local height = tonumber(redis.call('HGET', KEYS[1], 'height'))
local size = tonumber(redis.call('HGET', KEYS[1], 'tile_size'))
local scene = redis.call('HGET', KEYS[1], 'scene')
local have = {}
for _, t in ipairs(redis.call('SMEMBERS', KEYS[2])) do have[tonumber(t)] = true end
-- a lost stream (or one without its group) comes back with the group; BUSYGROUP is fine
pcall(redis.call, 'XGROUP', 'CREATE', KEYS[3], 'workers', '0', 'MKSTREAM')
local entries = redis.call('XRANGE', KEYS[3], '-', '+')
for _, e in ipairs(entries) do
  local f = e[2]
  for i = 1, #f, 2 do if f[i] == 'tile' then have[tonumber(f[i + 1])] = true end end
end
local cols = math.ceil(width / size)
local added = 0
local done = redis.call('SCARD', KEYS[2])
for t = 0, total - 1 do
  if not have[t] then
    local x0 = (t % cols) * size
    local y0 = math.floor(t / cols) * size
    redis.call('XADD', KEYS[3], '*', 'job', ARGV[1], 'rev', rev, 'tile', t, 'x0', x0, 'y0', y0,
               'x1', math.min(x0 + size, width), 'y1', math.min(y0 + size, height), 'scene', scene)
    added = added + 1
  end
end
if done >= total and redis.call('SADD', KEYS[4], ARGV[1]) == 1 then
  redis.call('LPUSH', KEYS[5], ARGV[1])
  redis.call('LTRIM', KEYS[5], 0, 99)
end
return added
"""

# KEYS: job, tiles, events, farm events, active, assemble, dead, stats
# ARGV: job, entry, tile, deliveries, consumer, now, error
_DEADLETTER = (
    _LIB
    + """
pcall(redis.call, 'XACK', KEYS[2], 'workers', ARGV[2])
redis.call('XADD', KEYS[7], '*', 'job', ARGV[1], 'tile', ARGV[3], 'deliveries', ARGV[4],
           'consumer', ARGV[5], 'error', ARGV[7], 'at', ARGV[6])
redis.call('HINCRBY', KEYS[8], 'dead_letters', 1)
local status = redis.call('HGET', KEYS[1], 'status')
if status == 'queued' or status == 'rendering' then
  redis.call('HSET', KEYS[1], 'error', ARGV[7])
  status_event(KEYS[1], KEYS[3], KEYS[4], ARGV[1], 'failed', ARGV[6], ARGV[7])
  redis.call('ZREM', KEYS[5], ARGV[1])
  redis.call('SREM', KEYS[6], ARGV[1])
  redis.call('DEL', KEYS[2])
end
return 1
"""
)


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

    @property
    def rect(self) -> tuple[int, int, int, int]:
        return (self.x0, self.y0, self.x1, self.y1)

    @classmethod
    def from_entry(cls, entry: str, fields: dict, deliveries: int = 1) -> Tile:
        f = {_s(k): _s(v) for k, v in fields.items()}
        return cls(
            f["job"], int(f["rev"]), int(f["tile"]), int(f["x0"]), int(f["y0"]), int(f["x1"]),
            int(f["y1"]), f["scene"], _s(entry), deliveries,
        )  # fmt: skip


def _s(x) -> str:
    return x.decode() if isinstance(x, bytes) else str(x)


def now_s() -> float:
    return time.time()


def new_job_id() -> str:
    return secrets.token_hex(6)


def tile_rects(width: int, height: int, size: int) -> list[tuple[int, int, int, int]]:
    """Row-major tiles, the same numbering the reconciler recomputes in Lua."""
    return [
        (x, y, min(x + size, width), min(y + size, height))
        for y in range(0, height, size)
        for x in range(0, width, size)
    ]


class Queue:
    """All of the farm's Redis operations. One instance per process (thread-safe: redis-py's
    client is a connection pool)."""

    def __init__(self, client: redis.Redis):
        self.r = client
        self._commit = client.register_script(_COMMIT)
        self._renew = client.register_script(_RENEW)
        self._start = client.register_script(_START)
        self._finish = client.register_script(_FINISH)
        self._reconcile = client.register_script(_RECONCILE)
        self._deadletter = client.register_script(_DEADLETTER)

    @classmethod
    def from_url(cls, url: str, socket_timeout: float | None = None) -> Queue:
        """A Queue on its own connection pool. Workers pass a socket timeout: with its link
        cut, a worker must notice (and retry) instead of blocking until TCP gives up."""
        return cls(redis.Redis.from_url(
            url, health_check_interval=30, socket_timeout=socket_timeout,
            socket_connect_timeout=5, socket_keepalive=True,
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
        job_id: str | None = None,
    ) -> str:
        """Queue every tile of a new job atomically (MULTI/EXEC); the scene must be stored."""
        job = job_id or new_job_id()
        rects = tile_rects(width, height, tile_size)
        created = now_s()
        record = {
            "id": job, "name": name, "status": Status.QUEUED.value, "tiles_total": len(rects),
            "tiles_done": 0, "created_at": repr(created), "started_at": "", "finished_at": "",
            "error": "", "scene": scene_hash, "width": width, "height": height,
            "tile_size": tile_size, "priority": priority, "revision": 1, "rays": 0,
            "worker_seconds": 0, "spp": spp, "max_depth": max_depth,
        }  # fmt: skip
        p = self.r.pipeline(transaction=True)
        p.hset(k_job(job), mapping=record)
        p.zadd(K_JOBS, {job: int(created * 1000)})
        p.xgroup_create(k_tiles(job), GROUP, id="0", mkstream=True)
        for t, (x0, y0, x1, y1) in enumerate(rects):
            p.xadd(k_tiles(job), {"job": job, "rev": 1, "tile": t, "x0": x0, "y0": y0,
                                  "x1": x1, "y1": y1, "scene": scene_hash})  # fmt: skip
        p.zadd(K_ACTIVE, {job: priority})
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
        ints = ("tiles_total", "tiles_done", "width", "height", "tile_size", "priority",
                "revision", "rays", "spp", "max_depth")  # fmt: skip
        out: dict = {k: f.get(k, "") for k in JOB_FIELDS}
        for k in ints:
            out[k] = int(f.get(k) or 0)
        out["worker_seconds"] = float(f.get("worker_seconds") or 0.0)
        for k in ("created_at", "started_at", "finished_at"):
            out[k] = float(f[k]) if f.get(k) else None
        return out

    def job_ids(self, offset: int = 0, limit: int = 100) -> list[str]:
        """Newest first."""
        return [_s(j) for j in self.r.zrevrange(K_JOBS, offset, offset + limit - 1)]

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
            keys=[k_job(job), k_tiles(job), k_events(job), K_EVENTS, K_ACTIVE, K_ASSEMBLE],
            args=[job, status.value, repr(now_s()), error],
        )

    def delete(self, job: str) -> bool:
        """Remove a finished job and all its data. False if it is still live or unknown."""
        rec = self.job(job)
        if rec is None or rec["status"] in LIVE:
            return False
        self.r.delete(k_job(job), k_tiles(job), k_done(job), k_pixels(job), k_events(job))
        self.r.zrem(K_JOBS, job)
        return True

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
                    self._start(keys=[k_job(job), k_events(job), K_EVENTS],
                                args=[job, repr(now_s())])  # fmt: skip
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

    def renew(self, tile: Tile, consumer: str) -> bool:
        """Reset our lease on the tile; False when it is no longer ours."""
        return bool(self._renew(keys=[k_tiles(tile.job)], args=[tile.entry, consumer]))

    def commit(self, tile: Tile, consumer: str, pixels: bytes, rays: int, seconds: float) -> str:
        """Store a rendered tile exactly once. Returns committed, duplicate, lost, stale or gone:
        only `committed` counted anything."""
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
                ],
            )  # fmt: skip
        )

    def dead_letter(self, tile: Tile, consumer: str, error: str) -> None:
        """Give up on a tile: record it, fail its job (the other jobs go on)."""
        self._deadletter(
            keys=[k_job(tile.job), k_tiles(tile.job), k_events(tile.job), K_EVENTS, K_ACTIVE,
                  K_ASSEMBLE, K_DEAD, K_STATS],
            args=[tile.job, tile.entry, tile.tile, tile.deliveries, consumer, repr(now_s()),
                  error],
        )  # fmt: skip

    # -- the service's side: reconciling and assembling -----------------------------------------
    def reconcile(self, job: str) -> int:
        """Re-queue tiles neither committed nor queued; hand complete jobs to the assembler."""
        return int(self._reconcile(keys=[k_job(job), k_done(job), k_tiles(job), K_ASSEMBLE,
                                         K_WAKE], args=[job]))  # fmt: skip

    def reconcile_all(self) -> int:
        return sum(self.reconcile(j) for j in self.active_jobs(limit=10_000))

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
        return {int(k): v for k, v in self.r.hgetall(k_pixels(job)).items()}

    def committed_tiles(self, job: str) -> set[int]:
        return {int(t) for t in self.r.smembers(k_done(job))}

    # -- heartbeats -----------------------------------------------------------------------------
    def heartbeat(self, worker: str, info: dict, ttl_s: float) -> None:
        now = now_s()
        p = self.r.pipeline(transaction=False)
        p.hset(k_worker(worker), mapping={**info, "heartbeat": repr(now)})
        p.set(k_alive(worker), "1", px=int(ttl_s * 1000))
        p.zadd(K_WORKERS, {worker: int(now * 1000)})
        p.execute()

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
        self.r.hset(k_worker(worker), mapping={**(info or {}), "current": ""})

    # -- events ---------------------------------------------------------------------------------
    def last_event_id(self, job: str | None = None) -> str:
        """The newest event's id ("0-0" for none): where a new listener starts."""
        last = self.r.xrevrange(k_events(job) if job else K_EVENTS, count=1)
        return _s(last[0][0]) if last else "0-0"

    def events(self, job: str | None, last_id: str = "0-0", block_ms: int = 15_000):
        """[(event id, {field: value})] after last_id, waiting up to block_ms."""
        key = k_events(job) if job else K_EVENTS
        res = self.r.xread({key: last_id}, count=500, block=block_ms)
        return [(_s(i), {_s(k): _s(v) for k, v in f.items()}) for _, es in res or [] for i, f in es]

    # -- metrics --------------------------------------------------------------------------------
    def job_counts(self, limit: int = 100_000) -> dict[str, int]:
        """Jobs per status (one pipelined HGET per job)."""
        ids = self.job_ids(limit=limit)
        p = self.r.pipeline(transaction=False)
        for j in ids:
            p.hget(k_job(j), "status")
        counts: dict[str, int] = {}
        for st in p.execute() if ids else []:
            if st is not None:
                counts[_s(st)] = counts.get(_s(st), 0) + 1
        return counts

    def ping(self) -> bool:
        return bool(self.r.ping())

    def stats(self) -> dict[str, float]:
        return {_s(k): float(v) for k, v in self.r.hgetall(K_STATS).items()}

    def queue_depth(self) -> int:
        """Outstanding tiles (queued or being rendered) over all live jobs."""
        p = self.r.pipeline(transaction=False)
        jobs = self.active_jobs(limit=10_000)
        for j in jobs:
            p.xlen(k_tiles(j))
        return int(sum(p.execute())) if jobs else 0

    def dead_letters(self, count: int = 100) -> list[dict]:
        return [{_s(k): _s(v) for k, v in f.items()} | {"id": _s(i)}
                for i, f in self.r.xrevrange(K_DEAD, count=count)]  # fmt: skip
