"""One reader of the Redis event streams per API process, shared by every open SSE stream.

A stream that has caught up with Redis (sse.py reads the backlog itself, with short
non-blocking reads) waits on its `Subscription` here instead of on a blocking XREAD of its own:
the `StreamBroker` task does one blocking XREAD for every events stream that has a listener,
and hands each batch of new events to all of that stream's subscriptions. So the Redis
connections an API process uses no longer grow with its viewers: one for the broker, plus the
short reads' thread limiter (service/app.py).

No event is missed between the backlog and the live events: a subscription is registered
before its stream reads the backlog, and a stream's cursor here starts at its newest event as
of that registration; so every later event reaches the subscription, and everything up to it
is in the backlog. Events a stream has already sent (ids up to its own last id) are skipped
there. A subscription that falls far behind (a client that stops reading) is marked
`overflowed`, its batches dropped, and its stream goes back to reading Redis from its last id.

`close()` (the server is shutting down) ends every open stream: its subscription wakes up
`closed` and its SSE stream returns, so the server stops at once instead of waiting out its
graceful-shutdown timeout and cancelling the streams (with a traceback each).
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

import anyio
import anyio.to_thread
import redis

from worker.queue import Queue

log = logging.getLogger("rayfarm.streams")
BLOCK_MS = 250  # the broker's XREAD BLOCK: how soon a stream joining the read is read too
MAX_BATCHES = 256  # batches a subscription holds before it is overflowed
RETRY_S = 1.0  # after a Redis error

Event = tuple[str, dict[str, str]]


class Subscription:
    """New events of one events stream (`job`, None for the farm's) for one SSE stream."""

    def __init__(self, job: str | None) -> None:
        self.job = job
        self.overflowed = False
        self.closed = False  # the server is shutting down: the stream ends
        self._batches: deque[list[Event]] = deque()
        self._ready = anyio.Event()

    def push(self, events: list[Event]) -> None:
        if len(self._batches) >= MAX_BATCHES:
            self._batches.clear()
            self.overflowed = True
        else:
            self._batches.append(events)
        self._ready.set()

    def close(self) -> None:
        self.closed = True
        self._ready.set()

    async def wait(self, timeout_s: float) -> bool:
        """Wait until there are events (or an overflow); False after timeout_s without."""
        if not self._ready.is_set():
            with anyio.move_on_after(timeout_s):
                await self._ready.wait()
        return self._ready.is_set()

    def take(self) -> tuple[list[Event], bool]:
        """(the events pushed since the last take, oldest first; whether it overflowed)."""
        events = [e for batch in self._batches for e in batch]
        overflowed = self.overflowed
        self._batches.clear()
        self.overflowed = False
        self._ready = anyio.Event()
        return events, overflowed


class StreamBroker:
    """`run()` is the reader task (the app's lifespan starts it); `subscribe(job)` is for the
    SSE streams. Everything but the XREAD itself runs on the event loop, so needs no lock."""

    def __init__(self, queue: Queue, block_ms: int = BLOCK_MS) -> None:
        self.queue = queue
        self.block_ms = block_ms
        self._subs: dict[str | None, set[Subscription]] = {}
        self._cursors: dict[str | None, str] = {}
        self._limiter = anyio.CapacityLimiter(1)  # the broker's one thread, one connection
        self._wake = anyio.Event()
        self.closed = False

    def close(self) -> None:
        """End every open stream, and refuse new ones (on the event loop: server shutdown)."""
        self.closed = True
        for subs in self._subs.values():
            for sub in subs:
                sub.close()

    @asynccontextmanager
    async def subscribe(self, job: str | None) -> AsyncIterator[Subscription]:
        """A subscription to the events after now of `job`'s stream (None: the farm's)."""
        sub = Subscription(job)
        if self.closed:
            sub.close()
        self._subs.setdefault(job, set()).add(sub)
        try:
            if job not in self._cursors:
                newest = await anyio.to_thread.run_sync(self.queue.last_event_id, job)
                self._cursors.setdefault(job, newest)  # another subscriber's may be first
                self._wake.set()
            yield sub
        finally:
            subs = self._subs.get(job)
            if subs is not None:
                subs.discard(sub)
                if not subs:
                    del self._subs[job]
                    self._cursors.pop(job, None)

    @property
    def subscriptions(self) -> int:
        return sum(len(s) for s in self._subs.values())

    async def run(self) -> None:
        """Read every subscribed stream after its cursor, hand out what comes; until cancelled."""
        while True:
            cursors = {job: c for job, c in self._cursors.items() if job in self._subs}
            if not cursors:
                await self._wake.wait()
                self._wake = anyio.Event()
                continue
            try:
                got = await anyio.to_thread.run_sync(
                    self.queue.events_of, cursors, self.block_ms, limiter=self._limiter
                )
            except redis.RedisError as exc:  # the streams' own reads see it too
                log.warning("event streams: Redis unavailable (%s); retrying", exc)
                await anyio.sleep(RETRY_S)
                continue
            for job, events in got.items():
                if job not in self._cursors:  # every listener left meanwhile
                    continue
                self._cursors[job] = events[-1][0]
                for sub in list(self._subs.get(job, ())):
                    sub.push(events)
