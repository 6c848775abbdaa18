"""The API's error shape: `{"detail": "...", "errors": [{"loc": ..., "msg": ...}]}` for every 4xx.

`ApiError` carries no FastAPI dependency, so the pure upload and validation code can raise it.
"""

from __future__ import annotations

from typing import Any


class ApiError(Exception):
    """An error answered with `status_code` and a JSON body saying what is wrong and where."""

    def __init__(
        self,
        status_code: int,
        detail: str,
        errors: list[dict[str, Any]] | None = None,
        **extra: Any,
    ) -> None:
        super().__init__(detail)
        self.status_code = status_code
        self.detail = detail
        self.errors = errors if errors is not None else []
        self.extra = extra

    def body(self) -> dict[str, Any]:
        return {"detail": self.detail, "errors": self.errors, **self.extra}


def not_found(what: str, ident: str) -> ApiError:
    return ApiError(404, f"no {what} {ident!r}", [{"loc": "path.id", "msg": "not found"}])


def job_or_404(queue: Any, job_id: str) -> dict:
    """The job's record (worker.queue.Queue.job), or the 404 that names it."""
    rec = queue.job(job_id)
    if rec is None:
        raise not_found("job", job_id)
    return rec


def error_at(
    status_code: int, loc: str, msg: str, detail: str | None = None, **extra: Any
) -> ApiError:
    """An ApiError with one located problem; the detail defaults to 'loc: msg'."""
    return ApiError(status_code, detail or f"{loc}: {msg}", [{"loc": loc, "msg": msg}], **extra)
