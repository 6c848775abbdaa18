"""The API's error shape: `{"detail": "...", "errors": [{"loc": ..., "msg": ...}]}` for every 4xx.

`ApiError` carries no FastAPI dependency, so the pure upload and validation code can raise it.
"""

from __future__ import annotations

from typing import Any

from worker.keys import valid_job_id

SHOWN_ID = 64  # an id is quoted in a 404 up to this many characters


class ApiError(Exception):
    """An error answered with `status_code` and a JSON body saying what is wrong and where."""

    def __init__(
        self,
        status_code: int,
        detail: str,
        errors: list[dict[str, Any]] | None = None,
        *,
        headers: dict[str, str] | None = None,
        **extra: Any,
    ) -> None:
        super().__init__(detail)
        self.status_code = status_code
        self.detail = detail
        self.errors = errors if errors is not None else []
        self.headers = headers  # sent with the answer (WWW-Authenticate on a 401)
        self.extra = extra

    def body(self) -> dict[str, Any]:
        return {"detail": self.detail, "errors": self.errors, **self.extra}


def not_found(what: str, ident: str) -> ApiError:
    shown = ident if len(ident) <= SHOWN_ID else ident[:SHOWN_ID] + "..."
    return ApiError(404, f"no {what} {shown!r}", [{"loc": "path.id", "msg": "not found"}])


def job_or_404(queue: Any, job_id: str) -> dict:
    """The job's record (worker.queue.Queue.job), or the 404 that names it. An id that is not a
    well-formed job id is a 404 before it comes near Redis (a key name made of it could be
    another key's: 'abc:pixels')."""
    if not valid_job_id(job_id):
        raise not_found("job", job_id)
    rec = queue.job(job_id)
    if rec is None:
        raise not_found("job", job_id)
    return rec


def error_at(
    status_code: int, loc: str, msg: str, detail: str | None = None, **extra: Any
) -> ApiError:
    """An ApiError with one located problem; the detail defaults to 'loc: msg'."""
    return ApiError(status_code, detail or f"{loc}: {msg}", [{"loc": loc, "msg": msg}], **extra)
