"""Bounds on slow clients: a request's head must arrive within `header_timeout_s` (the connection
is closed), and a body must keep coming, each chunk within `body_timeout_s` of the last (a 408).

uvicorn has neither: it waits for a request head for ever (its keep-alive timeout only runs
between requests), and an app's `receive()` waits for ever for a half-sent body. So the head is
timed in the h11 protocol (`TimedH11Protocol`, also bounding a head's size with h11's
`max_incomplete_event_size`, and answering a bad head in JSON), the body in an ASGI middleware
(`BodyTimeout`).
"""

from __future__ import annotations

import asyncio
import json
from typing import Any

import anyio
import h11
from uvicorn.protocols.http.h11_impl import H11Protocol

from .errors import ApiError

MAX_HEAD_BYTES = 64 * 1024  # a request line and headers larger than this are a 400 (h11)


class TimedH11Protocol(H11Protocol):
    """uvicorn's h11 protocol, closing a connection whose request head is not complete within
    `header_timeout_s` of its first byte (or of the connection's opening)."""

    header_timeout_s = 10.0  # set by `protocol_class`

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        self._head_timer: asyncio.TimerHandle | None = None
        super().connection_made(transport)
        self._watch_head()

    def data_received(self, data: bytes) -> None:
        super().data_received(data)
        self._watch_head()

    def connection_lost(self, exc: Exception | None) -> None:
        self._stop_head_timer()
        super().connection_lost(exc)

    def _watch_head(self) -> None:
        """Time the head while the client has not sent a whole one (h11 state IDLE)."""
        if self.conn.their_state is h11.IDLE:
            if self._head_timer is None:
                self._head_timer = self.loop.call_later(self.header_timeout_s, self._head_late)
        else:
            self._stop_head_timer()

    def _stop_head_timer(self) -> None:
        if self._head_timer is not None:
            self._head_timer.cancel()
            self._head_timer = None

    def send_400_response(self, msg: str) -> None:
        """uvicorn's answer to a malformed or oversized head, in the API's JSON error shape
        (uvicorn sends text/plain)."""
        error = {"detail": f"bad request: {msg}", "errors": [{"loc": "request", "msg": msg}]}
        body = json.dumps(error).encode()
        headers = [(b"content-type", b"application/json"), (b"connection", b"close")]
        for event in (h11.Response(status_code=400, headers=headers, reason=b"Bad Request"),
                      h11.Data(data=body), h11.EndOfMessage()):  # fmt: skip
            self.transport.write(self.conn.send(event))
        self.transport.close()

    def _head_late(self) -> None:
        self._head_timer = None
        if self.conn.their_state is h11.IDLE and not self.transport.is_closing():
            self.transport.close()


def protocol_class(header_timeout_s: float) -> type[TimedH11Protocol]:
    """TimedH11Protocol with this timeout (uvicorn makes one instance per connection)."""
    return type("TimedH11Protocol", (TimedH11Protocol,), {"header_timeout_s": header_timeout_s})


def server_options(header_timeout_s: float) -> dict[str, Any]:
    """uvicorn.Config keyword arguments for the API: the timed h11 protocol, a bounded head,
    and idle keep-alive connections closed after 5 s (uvicorn's default, said here)."""
    return {
        "http": protocol_class(header_timeout_s),
        "h11_max_incomplete_event_size": MAX_HEAD_BYTES,
        "timeout_keep_alive": 5,
    }


class BodyTimeout:
    """ASGI middleware: while a request body is incomplete, each `receive()` waits at most
    `timeout_s`; a late chunk raises a 408 ApiError in the app (answered in the error shape),
    and the request then reads as disconnected."""

    def __init__(self, app: Any, timeout_s: float) -> None:
        self.app, self.timeout_s = app, timeout_s

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        state = {"body_done": False, "timed_out": False}

        async def timed_receive() -> dict:
            if state["timed_out"]:
                return {"type": "http.disconnect"}
            if state["body_done"]:  # e.g. a streaming response listening for the disconnect
                return await receive()
            try:
                with anyio.fail_after(self.timeout_s):
                    message = await receive()
            except TimeoutError:
                state["timed_out"] = True
                msg = f"no part of the body came for {self.timeout_s:g} s"
                raise ApiError(408, f"request body timeout: {msg}",
                               [{"loc": "body", "msg": msg}]) from None  # fmt: skip
            if message["type"] != "http.request" or not message.get("more_body", False):
                state["body_done"] = True
            return message

        await self.app(scope, timed_receive, send)
