"""The API's JSON shapes (pydantic models, shown at /docs) and their making from Queue records."""

from __future__ import annotations

import time
from datetime import UTC, datetime
from typing import Any

from pydantic import BaseModel, Field

from worker.queue import FINISHED


class JobStats(BaseModel):
    rays: int = Field(description="rays traced so far (all kinds)")
    worker_seconds: float = Field(description="seconds workers spent rendering committed tiles")


class Job(BaseModel):
    id: str
    name: str
    status: str = Field(description="queued, rendering, paused, done, failed or cancelled")
    tiles_total: int
    tiles_done: int
    progress: float = Field(description="tiles_done / tiles_total, 0..1")
    eta_s: float | None = Field(description="seconds left at the rate since started_at")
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
        [], description="workers kept off the job: 3 of its tiles raised on each (a retry "
        "clears it)")  # fmt: skip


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
        "max_live_jobs (queued or rendering, per token name), max_farm_jobs (live, all users)"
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


def eta_seconds(rec: dict[str, Any], now: float) -> float | None:
    """(total − done) × elapsed / done since started_at; None before a tile or once finished."""
    done, total, started = rec["tiles_done"], rec["tiles_total"], rec["started_at"]
    if rec["status"] in FINISHED or not done or started is None:
        return None
    return max(0.0, (total - done) * max(0.0, now - started) / done)


def job_view(rec: dict[str, Any], now: float | None = None,
             behind: str | None = None) -> dict[str, Any]:  # fmt: skip
    """A Queue.job record as the API's Job JSON; `behind`: the job it is queued behind."""
    now = time.time() if now is None else now
    total = rec["tiles_total"]
    return {
        "id": rec["id"],
        "name": rec["name"],
        "status": rec["status"],
        "tiles_total": total,
        "tiles_done": rec["tiles_done"],
        "progress": rec["tiles_done"] / total if total else 0.0,
        "eta_s": None if behind else eta_seconds(rec, now),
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
