"""/healthz and /metrics (served at the root and under /api/v1)."""

from __future__ import annotations

from typing import Annotated

import redis
from fastapi import APIRouter, Depends, Response
from fastapi.responses import JSONResponse, PlainTextResponse
from prometheus_client import CONTENT_TYPE_LATEST, CollectorRegistry

from worker.queue import Queue

from ..deps import get_metrics_registry, get_queue
from ..metrics import render_metrics

router = APIRouter(tags=["health"])


@router.get("/healthz", summary="200 when the API can reach Redis, else 503")
def healthz(queue: Annotated[Queue, Depends(get_queue)]) -> JSONResponse:
    try:
        queue.ping()
    except redis.RedisError as exc:
        return JSONResponse({"redis": "unreachable", "detail": str(exc)}, status_code=503)
    return JSONResponse({"redis": "ok"})


@router.get(
    "/metrics",
    response_class=Response,
    responses={200: {"content": {CONTENT_TYPE_LATEST: {}}, "description": "Prometheus text"}},
    summary="The farm's metrics, in the Prometheus text format",
)
def metrics(registry: Annotated[CollectorRegistry, Depends(get_metrics_registry)]) -> Response:
    try:
        return Response(render_metrics(registry), media_type=CONTENT_TYPE_LATEST)
    except redis.RedisError as exc:
        return PlainTextResponse(f"# Redis unreachable: {exc}\n", status_code=503)
