"""FastAPI dependencies: what the routes take from the running app (tests may override them)."""

from __future__ import annotations

from typing import Annotated

import anyio
from fastapi import Depends, Request
from prometheus_client import CollectorRegistry

from worker.controls import JobControls
from worker.history import History
from worker.queue import Queue

from .previews import PreviewCache
from .settings import Settings
from .streams import StreamBroker


def get_queue(request: Request) -> Queue:
    """The process's Queue (one Redis connection pool), made by the app's lifespan."""
    return request.app.state.queue


def get_controls(request: Request) -> JobControls:
    """The operator's actions (worker/controls.py) on the process's Queue."""
    return request.app.state.controls


def get_app_settings(request: Request) -> Settings:
    return request.app.state.settings


def get_previews(request: Request) -> PreviewCache:
    return request.app.state.previews


def get_sse_limiter(request: Request) -> anyio.CapacityLimiter:
    """The thread limiter for SSE's short reads (kept apart from the request pool's)."""
    return request.app.state.sse_limiter


def get_broker(request: Request) -> StreamBroker:
    """The process's one reader of the event streams, which every SSE stream waits on."""
    return request.app.state.broker


def get_history(request: Request) -> History:
    """The farm's throughput history (worker/history.py) on the process's Redis client."""
    return request.app.state.history


def get_metrics_registry(request: Request) -> CollectorRegistry:
    return request.app.state.metrics


# the dependencies as route parameter types (FastAPI's Annotated style), one definition each
QueueDep = Annotated[Queue, Depends(get_queue)]
ControlsDep = Annotated[JobControls, Depends(get_controls)]
SettingsDep = Annotated[Settings, Depends(get_app_settings)]
PreviewsDep = Annotated[PreviewCache, Depends(get_previews)]
BrokerDep = Annotated[StreamBroker, Depends(get_broker)]
LimiterDep = Annotated[anyio.CapacityLimiter, Depends(get_sse_limiter)]
RegistryDep = Annotated[CollectorRegistry, Depends(get_metrics_registry)]
HistoryDep = Annotated[History, Depends(get_history)]
