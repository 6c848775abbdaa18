"""/healthz and /metrics (served at the root and under /api/v1)."""

from __future__ import annotations

import redis
from fastapi import APIRouter, Response
from fastapi.responses import JSONResponse, PlainTextResponse
from prometheus_client import CONTENT_TYPE_LATEST

from ..auth import PrincipalDep
from ..deps import QueueDep, RegistryDep
from ..metrics import render_metrics
from ..views import ErrorBody

router = APIRouter(tags=["health"])


@router.get("/healthz", summary="200 when the API can reach Redis, else 503")
def healthz(queue: QueueDep) -> JSONResponse:
    try:
        queue.ping()
    except redis.RedisError as exc:
        return JSONResponse({"redis": "unreachable", "detail": str(exc)}, status_code=503)
    return JSONResponse({"redis": "ok"})


@router.get(
    "/metrics",
    response_class=Response,
    responses={
        200: {"content": {CONTENT_TYPE_LATEST: {}}, "description": "Prometheus text"},
        401: {"model": ErrorBody, "description": "no token, or an unknown or revoked one"},
        503: {"model": ErrorBody, "description": "Redis is unreachable"},
    },
    summary="The farm's metrics, in the Prometheus text format",
)
def metrics(registry: RegistryDep, _principal: PrincipalDep) -> Response:
    """Any valid token (Prometheus: `authorization: {credentials: TOKEN}`): the figures are
    farm-wide counts, never a job's id or contents."""
    try:
        return Response(render_metrics(registry), media_type=CONTENT_TYPE_LATEST)
    except redis.RedisError as exc:
        return PlainTextResponse(f"# Redis unreachable: {exc}\n", status_code=503)
