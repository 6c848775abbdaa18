"""/api/v1/throughput: the farm's running totals over the last minutes (worker/history.py), for
the dashboard's throughput chart."""

from __future__ import annotations

from typing import Annotated

import redis
from fastapi import APIRouter, Query

from worker.history import KEEP_S

from ..deps import HistoryDep
from ..errors import ApiError
from ..views import ErrorBody, Throughput

router = APIRouter(tags=["farm"])


@router.get(
    "/throughput",
    response_model=Throughput,
    responses={503: {"model": ErrorBody, "description": "Redis is unreachable"}},
    summary="The whole farm's running totals of tiles done and rays, sampled every few seconds "
    "over the last since_s seconds (at most 30 min kept), and now (any token)",
)
def get_throughput(
    history: HistoryDep,
    since_s: Annotated[
        float, Query(gt=0, le=KEEP_S, description="how far back, seconds (at most 1800)")
    ] = 300.0,
) -> dict:
    """Any valid token: the figures are farm-wide counts (those of /metrics'
    rayfarm_tiles_done_total and rayfarm_rays_total), never a job's. A rate is the change of a
    total between two samples over their times' difference; the totals start again from 0 if
    the farm's Redis is emptied."""
    try:
        return {"period_s": history.period_s, **history.since(since_s)}
    except redis.RedisError as exc:
        raise ApiError(503, f"Redis unreachable: {exc}") from exc
