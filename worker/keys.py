"""The names of the farm's Redis keys (worker/queue.py is the protocol that uses them).

Keys (prefix `rf:`; job ids are 12 hex characters, scene ids are sha256 hex):

    rf:jobs                ZSET    job id → created_at (epoch ms); listings are newest first
    rf:active              ZSET    job id → priority; jobs whose tiles workers take (higher first,
                                   then older first)
    rf:job:{id}            HASH    the job record, fields JOB_FIELDS (strings in Redis)
    rf:job:{id}:tiles      STREAM  the job's outstanding tiles, consumer group GROUP;
                                   entry = TILE_FIELDS (plain strings). Entries are deleted when
                                   committed, never trimmed (trimming would drop pending ones).
    rf:job:{id}:done       SET     committed tile indices: first writer wins
    rf:job:{id}:pixels     HASH    tile index → raw little-endian float32 RGB, row-major (h, w, 3)
                                   (worker/pixels.py); tiles as tracer.tiles.tile_grid
    rf:job:{id}:events     STREAM  the job's events for SSE (tile|status), capped ~EVENTS_MAXLEN
    rf:job:{id}:scan       HASH    the reconciler's pass over a job with tiles missing: rev,
                                   phase (stream|tiles), cursor (reconcile.lua)
    rf:job:{id}:seen       SET     tile indices that pass found in the stream
    rf:job:{id}:log        HASH    tile index → "worker TAB seconds TAB deliveries" of its commit
                                   (the task view, GET /jobs/{id}/tiles?detail=true)
    rf:job:{id}:errors     HASH    tile index → "worker TAB deliveries TAB error" of its last
                                   failure (kept across a retry: the tile's last error)
    rf:job:{id}:fails      HASH    worker → how many of the job's tiles raised on it
    rf:job:{id}:blocked    SET     workers kept off the job: BLOCK_AFTER of its tiles raised on
                                   each (the per-job blocklist; a retry clears it)
    rf:scene:{hash}        STRING  msgpack {"doc": scene JSON text, "assets": {path: bytes}},
                                   written once per content hash (SET NX), shared by jobs; it
                                   expires SCENE_GRACE_MS after its last job is deleted
    rf:scene:{hash}:jobs   SET     the jobs that use the scene
    rf:owner:{name}:jobs   ZSET    the jobs of one token name (the job's `owner`) → created_at
                                   (epoch ms), for a user's listing
    rf:owner:{name}:live   SET     that owner's jobs that were live when last looked at (pruned
                                   by Queue.live_jobs_of: it counts only queued and rendering)
    rf:finished            ZSET    finished job id → finished_at (epoch ms), for the sweep
    rf:assemble            SET     jobs whose tiles are all committed, for the assembler
    rf:assemble:wake       LIST    job ids pushed (WAKE_MAXLEN kept) when a job joins rf:assemble:
                                   the assembler blocks on it (BLPOP) instead of polling
    rf:dead                STREAM  dead letters: job, tile, deliveries, consumer, error
    rf:events              STREAM  farm-wide events (job status changes), capped ~EVENTS_MAXLEN
    rf:workers             ZSET    worker id → last heartbeat (epoch ms)
    rf:worker:{id}         HASH    host, pid, started_at, current, tiles_done, rays, busy_s;
                                   drain = "1" once POST /workers/{id}/drain asked it to stop
    rf:worker:{id}:alive   STRING  "1" with a TTL of ALIVE_BEATS heartbeats: gone = dead
    rf:stats               HASH    farm counters: tiles_done, rays, dead_letters, tile_s_sum,
                                   tile_s:<bucket>; jobs_submitted, jobs_done, jobs_failed,
                                   jobs_cancelled (each finish counted); job_s_sum and
                                   job_s:<bucket> (done jobs' seconds from submission)
    rf:history             STREAM  the farm's running totals tiles_done and rays (rf:stats)
                                   sampled every few seconds, ~30 min kept (worker/history.py)

The API's tokens and sessions are under `rfauth:` (service/tokens.py), outside the pattern
`rf:*` that the workers' Redis ACL user may touch.

Job ids are checked (`valid_job_id`) before any client's string becomes part of a key; owner
names are token names (service/tokens.py NAME: letters, digits, ".", "_", "-").
"""

from __future__ import annotations

import re
import secrets

GROUP = "workers"  # the tile streams' consumer group (a name, like the keys')
ALL_JOBS = 10_000  # the most live jobs the reconciler, the queue depth and the metrics look at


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


def k_scan(job: str) -> str:
    return f"rf:job:{job}:scan"


def k_seen(job: str) -> str:
    return f"rf:job:{job}:seen"


def k_tile_log(job: str) -> str:
    return f"rf:job:{job}:log"


def k_errors(job: str) -> str:
    return f"rf:job:{job}:errors"


def k_fails(job: str) -> str:
    return f"rf:job:{job}:fails"


def k_blocked(job: str) -> str:
    return f"rf:job:{job}:blocked"


def k_state(job: str) -> str:
    """A progressive job's tiles between passes: what the next pass needs (worker/pixels.py)."""
    return f"rf:job:{job}:state"


def k_spp(job: str) -> str:
    """Samples per pixel of each committed tile of a progressive job (the convergence map)."""
    return f"rf:job:{job}:spp"


def k_settled(job: str) -> str:
    """A progressive job's tiles that no later pass refines."""
    return f"rf:job:{job}:settled"


def k_prepass(job: str) -> str:
    """A job's prepass results, computed once by one worker and read by every other: the
    radiosity solution (tracer/radiosity.py's bytes), keyed by what it is."""
    return f"rf:job:{job}:prepass"


def k_cost(job: str) -> str:
    """Each queued tile's predicted cost (the probe's or the pass before's): the schedule and
    the ETA's."""
    return f"rf:job:{job}:cost"


def k_scene(scene: str) -> str:
    return f"rf:scene:{scene}"


def k_scene_jobs(scene: str) -> str:
    return f"rf:scene:{scene}:jobs"


def k_owner_jobs(owner: str) -> str:
    return f"rf:owner:{owner}:jobs"


def k_owner_live(owner: str) -> str:
    return f"rf:owner:{owner}:live"


def k_worker(worker: str) -> str:
    return f"rf:worker:{worker}"


def k_alive(worker: str) -> str:
    return f"rf:worker:{worker}:alive"


K_JOBS, K_ACTIVE, K_ASSEMBLE, K_DEAD = "rf:jobs", "rf:active", "rf:assemble", "rf:dead"
K_WAKE, K_FINISHED = "rf:assemble:wake", "rf:finished"
K_EVENTS, K_WORKERS, K_STATS = "rf:events", "rf:workers", "rf:stats"
K_HISTORY = "rf:history"


WORKER_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9._:@-]{0,127}")  # a consumer name we accept


def valid_worker_id(value: str) -> bool:
    return isinstance(value, str) and WORKER_ID.fullmatch(value) is not None


JOB_ID = re.compile(r"[0-9a-f]{12}")  # new_job_id's format: 6 random bytes as lowercase hex


def new_job_id() -> str:
    return secrets.token_hex(6)


def valid_job_id(value: str) -> bool:
    """Whether a client's string is a well-formed job id (only such strings go into key names)."""
    return isinstance(value, str) and JOB_ID.fullmatch(value) is not None


# -- who may touch them ----------------------------------------------------------------------------
# The workers' own Redis ACL user (docker-compose.yml and deploy/k8s/redis.yaml create it with
# these rules; `rayfarm up` too): the farm's keys only (rf:*, so never the API's rfauth:*
# tokens), the commands of the tile protocol (reads, writes, streams, the Lua scripts), and
# nothing that could take the farm down or read it whole (-@dangerous: FLUSHALL, KEYS, CONFIG,
# ACL, DEBUG, SHUTDOWN, MONITOR, REPLICAOF...; no pub/sub channels). SCRIPT FLUSH stays
# allowed (Redis 6.2 cannot take one subcommand away): it costs the next calls a script reload.
WORKER_USER = "rayfarm-worker"
WORKER_ACL = (
    "resetkeys ~rf:* resetchannels -@all +@connection +@read +@write +@keyspace +@stream +@hash "
    "+@set +@sortedset +@string +@list +@scripting -@dangerous -@admin"
)
