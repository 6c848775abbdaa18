"""The FastAPI application: routers, error handlers, and a lifespan that owns the Redis pool and
the assembler thread.

    uvicorn --factory service.app:create_app

Every Redis call and every image encode runs in a worker thread (sync endpoints, or
`run_in_threadpool`), never on the event loop.
"""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

import anyio
import anyio.to_thread
import redis
from fastapi import Depends, FastAPI
from fastapi_offline import FastAPIOffline
from pydantic import SecretStr
from redis.backoff import ExponentialWithJitterBackoff
from redis.retry import Retry

from worker.controls import JobControls
from worker.history import History
from worker.queue import Queue

from .assembler import Assembler, start_assembler
from .auth import authenticate
from .handlers import install_error_handlers, install_error_schema
from .metrics import metrics_registry
from .previews import PreviewCache
from .routes import (
    controls,
    dashboard,
    events,
    health,
    images,
    jobs,
    limits,
    throughput,
    tokens,
    workers,
)
from .settings import Settings, get_settings
from .streams import StreamBroker
from .timeouts import BodyTimeout
from .tokens import ADMIN_NAME, Role, TokenStore
from .views import ErrorBody

log = logging.getLogger("rayfarm.service")
API = "/api/v1"
SSE_THREADS = 8  # the event streams' short reads (backlog, job record): threads and connections
JOIN_TIMEOUT_S = 5.0
AUTH_ERRORS = {
    401: {"model": ErrorBody, "description": "no token, or an unknown or revoked one"},
    403: {"model": ErrorBody, "description": "a user's token where an admin's is needed, or a "
          "cross-site request"},
}  # fmt: skip


def redis_client(url: str) -> redis.Redis:
    """The process's Redis client (a connection pool). The socket timeout outlasts the SSE
    streams' blocking reads; few, quick retries, so that /healthz answers 503 at once when Redis
    is down (the assembler retries on its own)."""
    return redis.Redis.from_url(
        url, health_check_interval=30, socket_connect_timeout=5, socket_timeout=60,
        socket_keepalive=True, retry=Retry(ExponentialWithJitterBackoff(cap=0.25, base=0.01), 3),
    )  # fmt: skip


@asynccontextmanager
async def lifespan(app: FastAPI) -> AsyncIterator[None]:
    settings: Settings = app.state.settings
    client = redis_client(settings.redis_url)
    queue = Queue(client)
    app.state.queue = queue
    app.state.controls = JobControls(queue)
    app.state.tokens = TokenStore(client)
    app.state.history = History(client, settings.history_period_s)
    app.state.metrics = metrics_registry(queue)
    app.state.sse_limiter = anyio.CapacityLimiter(SSE_THREADS)
    app.state.previews = PreviewCache()
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    thread = stop = None
    if settings.assembler:
        assembler = Assembler(
            queue,
            settings.data_dir,
            settings.assemble_interval_s,
            settings.reconcile_interval_s,
            settings.job_ttl_s,
            app.state.history,
        )
        app.state.assembler = assembler
        thread, stop = start_assembler(assembler)
    app.state.broker = StreamBroker(queue)
    try:
        async with anyio.create_task_group() as streams:  # the event streams' one reader
            streams.start_soon(app.state.broker.run)
            if settings.admin_token is not None:
                streams.start_soon(_register_admin, app.state.tokens, settings.admin_token)
            yield
            streams.cancel_scope.cancel()
    finally:
        if stop is not None:
            stop.set()
            thread.join(JOIN_TIMEOUT_S)
        client.close()


async def _register_admin(tokens: TokenStore, token: SecretStr) -> None:
    """Make RAYFARM_ADMIN_TOKEN the token named admin (rotating an old one), retrying while
    Redis is unreachable: the API serves (/healthz answers 503) in the meantime."""
    while True:
        try:
            await anyio.to_thread.run_sync(tokens.ensure, ADMIN_NAME, Role.ADMIN,
                                           token.get_secret_value())  # fmt: skip
            return
        except redis.RedisError as exc:
            log.warning("cannot register RAYFARM_ADMIN_TOKEN yet (%s); retrying", exc)
            await anyio.sleep(2.0)


def create_app(settings: Settings | None = None) -> FastAPI:
    """The API; `settings` default to the environment's (`get_settings()`)."""
    # /docs and /redoc from the package's own copies of Swagger UI and ReDoc (served under
    # /static-offline-docs), not from a CDN: they work where the farm has no internet
    app = FastAPIOffline(
        title="rayfarm",
        summary="A render farm for the rayfarm ray tracer",
        version="1",
        lifespan=lifespan,
    )
    app.state.settings = settings or get_settings()
    install_error_handlers(app)
    install_error_schema(app)
    app.add_middleware(BodyTimeout, timeout_s=app.state.settings.body_timeout_s)
    # every /api/v1 route needs a token (service/auth.py), but /healthz and signing in
    for module in (jobs, controls, images, events, workers, throughput, limits, tokens):
        app.include_router(module.router, prefix=API, dependencies=[Depends(authenticate)],
                           responses=AUTH_ERRORS)  # fmt: skip
    app.include_router(tokens.session, prefix=API, responses=AUTH_ERRORS)
    app.include_router(health.router)
    app.include_router(health.router, prefix=API, include_in_schema=False)
    app.include_router(dashboard.router)
    return app
