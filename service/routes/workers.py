"""/api/v1/workers: the workers seen lately, with their heartbeat and what they are doing."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from ..auth import AdminDep
from ..deps import QueueDep
from ..views import Worker, worker_view

router = APIRouter(tags=["workers"])


@router.get(
    "/workers",
    response_model=list[Worker],
    summary="Workers seen in the last hour, or the last since_s seconds (admin only)",
)
def list_workers(
    queue: QueueDep,
    _admin: AdminDep,
    alive: Annotated[bool | None, Query(description="only live (true) or dead (false)")] = None,
    since_s: Annotated[
        float,
        Query(gt=0, le=86_400, description="only workers whose last heartbeat is this recent"),
    ] = 3600.0,
) -> list[dict]:
    """Live workers first. `alive` is false once a worker missed three heartbeats or exited."""
    out = [worker_view(w) for w in queue.workers(since_s=since_s)]
    if alive is not None:
        out = [w for w in out if w["alive"] == alive]
    return sorted(out, key=lambda w: (not w["alive"], w["id"]))
