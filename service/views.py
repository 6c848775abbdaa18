"""The API's JSON shapes (pydantic models, shown at /docs) and their making from Queue records."""

from __future__ import annotations

import time
from datetime import UTC, datetime
from typing import Any

from pydantic import BaseModel, Field

from tracer.passes import fixed_bounds
from worker.queue import BLOCK_AFTER, FINISHED


class JobStats(BaseModel):
    rays: int = Field(description="rays traced so far (all kinds)")
    worker_seconds: float = Field(description="seconds workers spent rendering committed tiles")


class Job(BaseModel):
    id: str
    name: str
    status: str = Field(description="queued, rendering, paused, done, failed or cancelled")
    tiles_total: int
    tiles_done: int
    progress: float = Field(
        description="the share of the job's estimated work done, 0..1: by the tiles' measured "
        "or probed costs (tiles_done / tiles_total until there are any)"
    )
    eta_s: float | None = Field(
        description="seconds left: the pass's remaining predicted cost at its rate so far, and "
        "a progressive job's later passes as its tiles predict them")  # fmt: skip
    progressive: bool = Field(False, description="rendered in passes (POST /jobs?progressive)")
    pass_: int = Field(1, alias="pass", description="passes finished (1 for a job that is not "
                       "progressive)")  # fmt: skip
    passes: int = Field(1, description="passes planned; fewer when every tile settles early")
    finishing: bool = Field(False, description="asked to end after its current pass")
    prepass_s: float | None = Field(
        None,
        description="seconds of the job's first task, once per job: the radiosity "
        "solution of a scene with `radiosity`, the photon map of one with `caustics`, and the "
        "tiles' cost probe (null: none ran)",
    )
    created_at: str | None
    started_at: str | None
    finished_at: str | None
    error: str | None
    stats: JobStats
    width: int
    height: int
    tile_size: int
    priority: int
    scene: str = Field(description="the scene's content hash")
    owner: str | None = Field(None, description="the name of the token that submitted it")
    queued_behind: str | None = Field(
        None,
        description="the id of a job ahead in the workers' order (priority, then age) whose "
        "tiles are taken first: this one gets no new tile until they are (its eta_s is null "
        "then); 'another job' when that job is another user's",
    )


class JobTiles(BaseModel):
    tiles_total: int
    done: list[int] = Field(description="indices of the committed tiles, ascending")
    replay_from: str = Field(
        description="an event id ~10 s before the newest event: open /jobs/{id}/events with "
        "?last_event_id= this to get every later tile (and the last seconds again, for rates)"
    )


class TileDetail(BaseModel):
    tile: int
    rect: list[int] = Field(description="[x0, y0, x1, y1], pixels, x1 and y1 exclusive")
    state: str = Field(description="queued, rendering, done or failed")
    worker: str | None = Field(description="who rendered it (done), renders it, or last failed it")
    attempts: int = Field(description="deliveries of its task (0: never taken)")
    seconds: float | None = Field(description="render seconds of its committed result")
    error: str | None = Field(description="its last error (a dead letter)")


class JobTilesDetail(JobTiles):
    tiles: list[TileDetail]
    blocked_workers: list[str] = Field(
        [], description="workers kept off the job: block_after of its tiles raised on each "
        "(a retry clears it)")  # fmt: skip
    block_after: int = Field(BLOCK_AFTER, description="a worker on which this many of the "
                             "job's tiles raised is kept off it")  # fmt: skip


class ThroughputSample(BaseModel):
    t: float = Field(description="Unix time, seconds (Redis's clock, the same for every API "
                     "process)")  # fmt: skip
    tiles_done: int = Field(description="tiles committed by the whole farm, running total")
    rays: int = Field(description="rays traced in committed tiles, running total")


class Throughput(BaseModel):
    period_s: float = Field(description="the history's sampling period")
    now: ThroughputSample = Field(description="the totals at the time of this answer")
    samples: list[ThroughputSample] = Field(
        description="the history's samples of the last since_s seconds, oldest first")  # fmt: skip


class JobPatch(BaseModel):
    model_config = {"extra": "forbid"}
    priority: int | None = Field(None, ge=-1000, le=1000, description="higher first")
    name: str | None = Field(None, max_length=200)


class CurrentTile(BaseModel):
    job: str
    tile: int


class Worker(BaseModel):
    id: str
    host: str
    pid: int | None
    started_at: str | None
    last_heartbeat: str | None
    current: CurrentTile | None = Field(description="the tile being rendered, if any")
    tiles_done: int
    rays: int
    rays_per_second: float
    alive: bool
    draining: bool = Field(False, description="asked to stop after its current tile")
    exited_at: str | None = Field(None, description="when it stopped cleanly (null: running, "
                                  "or it died without saying so)")  # fmt: skip


class ErrorItem(BaseModel):
    loc: str
    msg: str


class ErrorBody(BaseModel):
    detail: str
    errors: list[ErrorItem] = []


class Limits(BaseModel):
    jobs: dict[str, int] = Field(
        description="what one job may cost: max_pixels (width x height), max_tiles, max_spp "
        "(image.spp or image.adaptive.max_spp), max_depth, max_samples (pixels x samples), "
        "max_live_jobs (queued or rendering, per token name), max_farm_jobs (live, all users), "
        "max_progressive_pixels (width x height of a progressive job), max_photons "
        "(caustics.photons)"
    )
    uploads: dict[str, int] = Field(
        description="max_upload_bytes (the body), max_unpacked_bytes (a zip), max_zip_entries"
    )
    timeouts: dict[str, float] = Field(
        description="header_timeout_s (a request's head), body_timeout_s (between body chunks)"
    )
    retention: dict[str, float] = Field(
        description="job_ttl_s: finished jobs older than this are deleted (0: kept for ever)"
    )
    fields: dict[str, list[int]] = Field(description="the [min, max] of tile_size and priority")


def iso(ts: float | None) -> str | None:
    """Epoch seconds → ISO 8601 UTC ('2025-01-31T12:00:00.000Z'), None stays None."""
    if ts is None:
        return None
    return datetime.fromtimestamp(ts, UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def pass_fraction(rec: dict[str, Any]) -> float:
    """The share of the current pass done: its tiles' predicted costs (the probe's, or the pass
    before's) committed over all, or tiles_done / tiles_total while there are no predictions."""
    total, done = rec["tiles_total"], rec["tiles_done"]
    if rec.get("cost_total", 0.0) > 0.0 and rec.get("cost_done", 0.0) > 0.0:
        return min(1.0, rec["cost_done"] / rec["cost_total"])
    return done / total if total else 0.0


def later_passes(rec: dict[str, Any]) -> float:
    """A progressive job's passes after the current one, as a multiple of the current one's
    cost. A fixed spp's passes trace 1, 1, 2, 4, ... samples per pixel: exact. An adaptive
    job's next pass costs r times this one, r what the pass's committed tiles predict for their
    next pass per second they took (pass_next / pass_seconds); in pass 1 (one sample a pixel)
    that is the rest of the first pass, and each round after it is taken to cost the same (half
    the pixels settle, the others' samples double: unknown until a round is measured); from pass
    2 on, each round costs r times the one before."""
    current = rec["pass"] + 1 if rec.get("progressive") else rec["passes"]
    if not rec.get("progressive") or rec.get("finishing") or current >= rec["passes"]:
        return 0.0
    if not rec.get("adaptive"):
        bounds = [0] + fixed_bounds(rec["spp"])
        counts = [b - a for a, b in zip(bounds, bounds[1:], strict=False)]
        return sum(counts[current:]) / counts[current - 1]
    if rec.get("pass_seconds", 0.0) <= 0.0:
        return 0.0
    r = rec["pass_next"] / rec["pass_seconds"]
    if current == 1:
        return r * (rec["passes"] - 1)
    return sum(r**k for k in range(1, rec["passes"] - current + 1))


def eta_seconds(rec: dict[str, Any], now: float) -> float | None:
    """Seconds left: the current pass's cost left (pass_fraction) at its rate since it started,
    plus the later passes (later_passes) at the same rate; None before a tile or once
    finished. One value for the job view, the list and `rayfarm submit --wait`."""
    started = rec.get("pass_started_at") or rec["started_at"]
    if rec["status"] in FINISHED or started is None or rec["started_at"] is None:
        return None
    frac = pass_fraction(rec)
    if frac <= 0.0:
        return None
    whole = max(0.0, now - started) / frac  # the current pass's wall time, predicted
    return max(0.0, whole * (1.0 - frac) + whole * later_passes(rec))


def progress(rec: dict[str, Any], eta: float | None, now: float) -> float:
    """0..1: the current pass's share for a job of one pass, else the share of the time since
    started_at that the ETA says is done."""
    if rec["status"] == "done":
        return 1.0
    if not rec.get("progressive"):
        return pass_fraction(rec)
    if eta is None or rec["started_at"] is None:
        return 0.0
    spent = max(0.0, now - rec["started_at"])
    return spent / (spent + eta) if spent + eta > 0 else 0.0


def job_view(rec: dict[str, Any], now: float | None = None,
             behind: str | None = None) -> dict[str, Any]:  # fmt: skip
    """A Queue.job record as the API's Job JSON; `behind`: the job it is queued behind."""
    now = time.time() if now is None else now
    total = rec["tiles_total"]
    estimate = eta_seconds(rec, now)  # progress's too, while queued behind another job
    eta = None if behind else estimate
    return {
        "id": rec["id"],
        "name": rec["name"],
        "status": rec["status"],
        "tiles_total": total,
        "tiles_done": rec["tiles_done"],
        "progress": progress(rec, estimate, now),
        "eta_s": eta,
        "progressive": bool(rec.get("progressive")),
        "pass": rec.get("pass", 1),
        "passes": rec.get("passes", 1),
        "finishing": bool(rec.get("finishing")),
        "prepass_s": rec.get("prepass_s") or None,
        "created_at": iso(rec["created_at"]),
        "started_at": iso(rec["started_at"]),
        "finished_at": iso(rec["finished_at"]),
        "error": rec["error"] or None,
        "stats": {"rays": rec["rays"], "worker_seconds": rec["worker_seconds"]},
        "width": rec["width"],
        "height": rec["height"],
        "tile_size": rec["tile_size"],
        "priority": rec["priority"],
        "scene": rec["scene"],
        "owner": rec.get("owner") or None,
        "queued_behind": behind,
    }


def _float(x: str | None) -> float | None:
    try:
        return float(x) if x else None
    except ValueError:
        return None


def _int(x: str | None) -> int:
    try:
        return int(float(x)) if x else 0
    except ValueError:
        return 0


def worker_view(info: dict[str, Any]) -> dict[str, Any]:
    """A Queue.workers entry (strings from the worker's hash) as the API's Worker JSON."""
    current = None
    job, sep, tile = (info.get("current") or "").rpartition(":")
    if sep and job and tile.isdigit():
        current = {"job": job, "tile": int(tile)}
    pid = info.get("pid")
    return {
        "id": info["id"],
        "host": info.get("host", ""),
        "pid": int(pid) if pid and pid.isdigit() else None,
        "started_at": iso(_float(info.get("started_at"))),
        "last_heartbeat": iso(_float(info.get("heartbeat"))),
        "current": current,
        "tiles_done": _int(info.get("tiles_done")),
        "rays": _int(info.get("rays")),
        "rays_per_second": _float(info.get("rays_per_s")) or 0.0,
        "alive": bool(info.get("alive")),
        "draining": info.get("drain") == "1",
        "exited_at": iso(_float(info.get("exited_at"))),
    }
