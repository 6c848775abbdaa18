"""Server-sent events from the Redis event streams.

Each SSE `id:` is the Redis stream entry id, so a client reconnecting with `Last-Event-ID` resumes
right after the last event it saw, across API restarts. A stream reads its backlog itself, with
short non-blocking XREADs in worker threads (their own capacity limiter, so open streams never
starve the request thread pool), then waits for new events on the process's one blocking reader
(service/streams.py): open streams hold no Redis connection while they wait. A comment line
keeps idle connections open. A job's stream ends after its final status event, and every
stream ends when the server shuts down (the broker closes its subscriptions).
"""

from __future__ import annotations

import json
import re
from collections.abc import AsyncIterator
from typing import Any

import anyio
import anyio.to_thread

from worker.queue import FINISHED, Queue

from .streams import Event, StreamBroker, Subscription

_STREAM_ID = re.compile(r"(\d{1,20})-(\d{1,20})")  # a Redis stream id: two 64-bit integers
U64 = 1 << 64
FINAL = {s.value for s in FINISHED}
DRAIN_MS = 1  # XREAD BLOCK 0 would wait forever; 1 ms is "whatever is there now"


def valid_last_id(value: str | None) -> str | None:
    """A Last-Event-ID that is a Redis stream id ('ms-seq', each below 2**64), else None."""
    m = _STREAM_ID.fullmatch((value or "").strip())
    if m is None or int(m[1]) >= U64 or int(m[2]) >= U64:
        return None
    return m[0]


def format_event(event_id: str, fields: dict[str, str]) -> tuple[str, str]:
    """(event name, SSE text) of one stream entry."""
    kind = fields.get("type", "message")
    if kind == "tile":
        data: dict[str, Any] = {
            "tile": int(fields.get("tile", -1)),
            "rect": json.loads(fields["rect"]) if fields.get("rect") else None,
            "worker": fields.get("worker", ""),
            "tiles_done": int(fields.get("tiles_done", 0)),
            "pass": int(fields.get("pass") or 1),
        }
    elif kind == "pass":  # a progressive job's pass is over
        data = {"pass": int(fields.get("pass") or 0), "passes": int(fields.get("passes") or 0)}
        if "job" in fields:
            data["job"] = fields["job"]
    elif kind == "status":
        data = {"status": fields.get("status", ""), "error": fields.get("error") or None}
        if "job" in fields:
            data["job"] = fields["job"]
    else:
        data = dict(fields)
    text = f"id: {event_id}\nevent: {kind}\ndata: {json.dumps(data, separators=(',', ':'))}\n\n"
    return kind, text


def _key(event_id: str) -> tuple[int, int]:
    ms, _, seq = event_id.partition("-")
    return int(ms), int(seq or 0)


async def _live(sub: Subscription, last: str, keepalive_s: float) -> AsyncIterator[Event]:
    """The broker's events after `last` until keepalive_s pass without one, or the subscription
    overflows (then the caller reads Redis again from its last id)."""
    after = _key(last)
    while await sub.wait(keepalive_s):
        if sub.closed:
            return
        events, overflowed = sub.take()
        for event_id, fields in events:
            if _key(event_id) > after:
                after = _key(event_id)
                yield event_id, fields
        if overflowed:
            return


async def job_events(
    queue: Queue,
    broker: StreamBroker,
    job: str,
    last_id: str | None,
    limiter: anyio.CapacityLimiter,
    keepalive_s: float = 15.0,
) -> AsyncIterator[str]:
    """A job's events after last_id; ends after the final status event (or once the job has
    finished and everything up to now was sent). The backlog comes from Redis (short reads),
    then the broker's live events; after a keep-alive period without any, the job's record is
    looked at again."""
    last = last_id or "0-0"
    yield "retry: 2000\n\n"
    async with broker.subscribe(job) as sub:
        while True:
            rec = await anyio.to_thread.run_sync(queue.job, job, limiter=limiter)
            finished = rec is None or rec["status"] in FINAL
            events = await anyio.to_thread.run_sync(
                queue.events, job, last, DRAIN_MS, limiter=limiter
            )
            for event_id, fields in events:
                last = event_id
                kind, text = format_event(event_id, fields)
                yield text
                if kind == "status" and fields.get("status") in FINAL:
                    return
            if events:
                continue  # (at most a batch at a time) read on
            if finished:  # its final event was before last_id: nothing more will come
                return
            quiet = True
            async for event_id, fields in _live(sub, last, keepalive_s):
                quiet = False
                last = event_id
                kind, text = format_event(event_id, fields)
                yield text
                if kind == "status" and fields.get("status") in FINAL:
                    return
            if sub.closed:
                return
            if quiet:
                yield ": keep-alive\n\n"


class _Owners:
    """Whose job each farm event is about, read once per job (a job's owner never changes), so
    that a user's farm stream shows its own jobs only. None: an admin's, every job."""

    CACHE = 10_000  # jobs remembered; past it the cache starts again

    def __init__(self, queue: Queue, owner: str | None, limiter: anyio.CapacityLimiter) -> None:
        self.queue, self.owner, self.limiter = queue, owner, limiter
        self.known: dict[str, str | None] = {}

    def _read(self, jobs: set[str]) -> dict[str, str | None]:
        return {j: self.queue.job_owner(j) for j in jobs}

    async def shown(self, events: list[Event]) -> list[Event]:
        if self.owner is None:
            return events
        new = {f.get("job", "") for _, f in events} - self.known.keys()
        if new:
            if len(self.known) + len(new) > self.CACHE:
                self.known.clear()
            self.known |= await anyio.to_thread.run_sync(self._read, new, limiter=self.limiter)
        return [(i, f) for i, f in events if self.known.get(f.get("job", "")) == self.owner]


def _public(events: list) -> list:
    """The farm's events a client sees: not the workers' wake-ups (`tiles`: a job's tiles were
    queued after it was created, by its cost probe or its next pass)."""
    return [(i, f) for i, f in events if f.get("type") != "tiles"]


async def farm_events(
    queue: Queue,
    broker: StreamBroker,
    last_id: str | None,
    limiter: anyio.CapacityLimiter,
    keepalive_s: float = 15.0,
    owner: str | None = None,
) -> AsyncIterator[str]:
    """Farm-wide events (job status changes) after last_id, or from now on; ends only with the
    server. With
    `owner`, only the events of that owner's jobs."""
    owners = _Owners(queue, owner, limiter)
    async with broker.subscribe(None) as sub:
        last = last_id or await anyio.to_thread.run_sync(queue.last_event_id, None, limiter=limiter)
        yield "retry: 2000\n\n"
        while True:
            events = await anyio.to_thread.run_sync(
                queue.events, None, last, DRAIN_MS, limiter=limiter
            )
            if events:
                last = events[-1][0]
            for event_id, fields in await owners.shown(_public(events)):
                yield format_event(event_id, fields)[1]
            if events:
                continue
            quiet = True
            async for event_id, fields in _live(sub, last, keepalive_s):
                quiet = False
                last = event_id
                for shown in await owners.shown(_public([(event_id, fields)])):
                    yield format_event(*shown)[1]
            if sub.closed:
                return
            if quiet:
                yield ": keep-alive\n\n"
