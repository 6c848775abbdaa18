"""Server-sent events: a job's tiles and status changes, and the farm's job status changes."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Header, Query
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import StreamingResponse

from ..auth import PrincipalDep, owned_job
from ..deps import BrokerDep, LimiterDep, QueueDep, SettingsDep
from ..errors import error_at
from ..sse import farm_events, job_events, valid_last_id
from ..views import ErrorBody

router = APIRouter(tags=["events"])


def resume_from(
    last_event_id: Annotated[str | None, Header(alias="Last-Event-ID")] = None,
    after: Annotated[
        str | None,
        Query(
            alias="last_event_id",
            description="resume after this event id (the Last-Event-ID "
            "header, which a browser's EventSource sends when it reconnects, wins)",
        ),
    ] = None,
) -> str | None:
    """Where a stream starts: after the Last-Event-ID header's id, else ?last_event_id=, else
    from the first event. An id that is not a Redis stream id ('ms-seq') is a 422 naming it."""
    for loc, value in (("header.Last-Event-ID", last_event_id), ("query.last_event_id", after)):
        if value is not None and value.strip():
            if valid_last_id(value) is None:
                raise error_at(422, loc, "not an event id (expected 'ms-seq', as sent in id:)")
            return valid_last_id(value)
    return None


ResumeDep = Annotated[str | None, Depends(resume_from)]
SSE_HEADERS = {"Cache-Control": "no-cache", "X-Accel-Buffering": "no"}
BAD_ID = {"model": ErrorBody, "description": "a malformed Last-Event-ID or last_event_id"}
STREAM = {"content": {"text/event-stream": {}}, "description": "an SSE stream"}


@router.get(
    "/jobs/{job_id}/events",
    response_class=StreamingResponse,
    responses={200: STREAM, 404: {"model": ErrorBody, "description": "no such job"}, 422: BAD_ID},
    summary="A job's events: `tile` per finished tile, `status` per status change",
)
async def job_event_stream(
    job_id: str,
    queue: QueueDep,
    broker: BrokerDep,
    limiter: LimiterDep,
    settings: SettingsDep,
    start: ResumeDep,
    principal: PrincipalDep,
) -> StreamingResponse:
    """`event: tile` data {tile, rect [x0,y0,x1,y1], worker, tiles_done}; `event: status` data
    {status, error}. `id:` is the Redis stream id: send it back as Last-Event-ID (or
    ?last_event_id=) to resume. The stream ends after the final status (done, failed,
    cancelled)."""
    await run_in_threadpool(owned_job, queue, job_id, principal)
    events = job_events(queue, broker, job_id, start, limiter, settings.keepalive_s)
    return StreamingResponse(events, media_type="text/event-stream", headers=SSE_HEADERS)


@router.get(
    "/events",
    response_class=StreamingResponse,
    responses={200: STREAM, 422: BAD_ID},
    summary="The farm's events: `status` (with `job`) whenever a job's status changes",
)
async def farm_event_stream(
    queue: QueueDep,
    broker: BrokerDep,
    limiter: LimiterDep,
    settings: SettingsDep,
    start: ResumeDep,
    principal: PrincipalDep,
) -> StreamingResponse:
    """A user sees its own jobs' changes; an admin every job's."""
    owner = None if principal.admin else principal.name
    events = farm_events(queue, broker, start, limiter, settings.keepalive_s, owner)
    return StreamingResponse(events, media_type="text/event-stream", headers=SSE_HEADERS)
