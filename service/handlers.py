"""Exception handlers: every error answer has the shape of `service.errors.ApiError.body()`, and
the OpenAPI document says so (its 422s are that shape, not FastAPI's HTTPValidationError)."""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from .errors import ApiError


def _loc(parts: tuple | list) -> str:
    return ".".join(str(p) for p in parts)


def install_error_handlers(app: FastAPI) -> None:
    """Answer ApiError, request validation errors and plain HTTP errors in the one shape."""

    @app.exception_handler(ApiError)
    async def _api_error(_request: Request, exc: ApiError) -> JSONResponse:
        # after a 408 the rest of the body is not read: the connection cannot be reused
        headers = {"Connection": "close"} if exc.status_code == 408 else {}
        headers.update(exc.headers or {})
        return JSONResponse(exc.body(), status_code=exc.status_code, headers=headers)

    @app.exception_handler(RequestValidationError)
    async def _validation(_request: Request, exc: RequestValidationError) -> JSONResponse:
        errors = [{"loc": _loc(e.get("loc", ())), "msg": e.get("msg", "")} for e in exc.errors()]
        summary = "; ".join(f"{e['loc']}: {e['msg']}" for e in errors)
        return JSONResponse({"detail": f"invalid request: {summary}", "errors": errors}, 422)

    @app.exception_handler(StarletteHTTPException)
    async def _http(_request: Request, exc: StarletteHTTPException) -> JSONResponse:
        return JSONResponse(
            {"detail": str(exc.detail), "errors": []},
            status_code=exc.status_code,
            headers=getattr(exc, "headers", None),
        )


VALIDATION = "invalid fields (or a job past a limit); `errors` lists each problem's location"
FASTAPI_422 = ("HTTPValidationError", "ValidationError")


def install_error_schema(app: FastAPI) -> None:
    """Document every 422 as the body the handlers above send (ErrorBody), not FastAPI's
    default HTTPValidationError ({"detail": [...]}), which no answer of this API has."""
    make = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is not None:
            return app.openapi_schema
        schema = make()
        for ops in schema.get("paths", {}).values():
            for op in ops.values():
                bad = op.get("responses", {}).get("422")
                if bad is None:
                    continue
                ref = bad.get("content", {}).get("application/json", {}).get("schema", {})
                if ref.get("$ref", "").rsplit("/", 1)[-1] in FASTAPI_422:
                    bad["description"] = VALIDATION
                    bad["content"] = {
                        "application/json": {"schema": {"$ref": "#/components/schemas/ErrorBody"}}
                    }
        for name in FASTAPI_422:
            schema.get("components", {}).get("schemas", {}).pop(name, None)
        app.openapi_schema = schema
        return schema

    app.openapi = openapi  # type: ignore[method-assign]
