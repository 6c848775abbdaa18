"""/api/v1/tokens (admin only) and /api/v1/session (the dashboard's sign-in).

POST   /tokens          {"name", "role"} → 201 {"name", "role", "token"}: the one time the
                        token is shown
GET    /tokens          names, roles, created_at, last_used (never the tokens)
DELETE /tokens/{name}   revoked at once (its sessions end with it)
POST   /session         a token (Bearer, or {"token"}) → a session cookie for the dashboard
GET    /session         who the caller is (name, role)
DELETE /session         sign out
"""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Body, Request, Response
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, Field

from ..auth import COOKIE, AdminDep, PrincipalDep, check_same_site, get_tokens, unauthorized
from ..deps import SettingsDep
from ..errors import ApiError, not_found
from ..tokens import NAME, NameTaken, Role, valid_name
from ..views import ErrorBody, iso

router = APIRouter(tags=["tokens"])
session = APIRouter(tags=["tokens"])  # signing in needs no session yet: no router-wide token
ERRORS = {
    400: {"model": ErrorBody, "description": "a body that is not JSON"},
    401: {"model": ErrorBody, "description": "no token, or an unknown or revoked one"},
    403: {"model": ErrorBody, "description": "not an admin's token, or a cross-site request"},
}


class NewToken(BaseModel):
    name: str = Field(
        pattern=f"^{NAME.pattern}$", description="who the token is for: a job's owner"
    )
    role: Literal["user", "admin"] = "user"


class CreatedToken(BaseModel):
    name: str
    role: str
    token: str = Field(description="shown this once: the server keeps only its sha256")


class TokenInfo(BaseModel):
    name: str
    role: str
    created_at: str | None
    last_used: str | None


class Session(BaseModel):
    name: str
    role: str


@router.post(
    "/tokens",
    status_code=201,
    response_model=CreatedToken,
    responses={**ERRORS, 409: {"model": ErrorBody, "description": "the name is taken"}},
    summary="Create a token (admin only)",
)
def create_token(body: NewToken, request: Request, _admin: AdminDep) -> dict:
    try:
        token = get_tokens(request).create(body.name, Role(body.role))
    except NameTaken:
        msg = f"a token named {body.name!r} exists: revoke it first (DELETE /tokens/{body.name})"
        raise ApiError(409, msg, [{"loc": "body.name", "msg": "name taken"}]) from None
    return {"name": body.name, "role": body.role, "token": token}


@router.get(
    "/tokens",
    response_model=list[TokenInfo],
    responses=ERRORS,
    summary="The tokens (admin only): names, roles, when created and last used",
)
def list_tokens(request: Request, _admin: AdminDep) -> list[dict]:
    return [
        t | {"created_at": iso(t["created_at"]), "last_used": iso(t["last_used"])}
        for t in get_tokens(request).list()
    ]


@router.delete(
    "/tokens/{name}",
    status_code=204,
    response_class=Response,
    responses={**ERRORS, 404: {"model": ErrorBody, "description": "no such token"}},
    summary="Revoke a token at once (admin only)",
)
def revoke_token(name: str, request: Request, _admin: AdminDep) -> Response:
    if not valid_name(name) or not get_tokens(request).revoke(name):
        raise not_found("token", name)
    return Response(status_code=204)


@session.post(
    "/session",
    response_model=Session,
    responses=ERRORS,
    summary="Sign in: a session cookie (HttpOnly, SameSite=Strict) for the dashboard",
)
async def open_session(
    request: Request,
    response: Response,
    settings: SettingsDep,
    token: Annotated[str | None, Body(embed=True, max_length=512)] = None,
) -> dict:
    """The token comes as `Authorization: Bearer TOKEN` or as JSON `{"token": ...}`."""
    store = get_tokens(request)
    header = request.headers.get("authorization", "")
    scheme, _, bearer = header.strip().partition(" ")
    given = token or (bearer.strip() if scheme.lower() == "bearer" else "")
    if not given:
        raise unauthorized('sign in with a token: {"token": ...} or Authorization: Bearer')
    check_same_site(request, settings, cookie=False)
    principal = await run_in_threadpool(store.lookup, given)
    if principal is None:
        raise unauthorized("unknown or revoked token")
    cookie = await run_in_threadpool(store.open_session, principal, settings.session_ttl_s)
    response.set_cookie(
        COOKIE,
        cookie,
        max_age=int(settings.session_ttl_s),
        path="/",
        httponly=True,
        samesite="strict",
        secure=request.url.scheme == "https",
    )
    return {"name": principal.name, "role": principal.role.value}


@session.get("/session", response_model=Session, responses=ERRORS, summary="Who is calling")
def whoami(principal: PrincipalDep) -> dict:
    return {"name": principal.name, "role": principal.role.value}


@session.delete(
    "/session",
    status_code=204,
    response_class=Response,
    responses=ERRORS,
    summary="Sign out: the session ends and its cookie is cleared",
)
def close_session(request: Request, _principal: PrincipalDep) -> Response:
    get_tokens(request).close_session(request.cookies.get(COOKIE, ""))
    response = Response(status_code=204)
    response.delete_cookie(COOKIE, path="/", httponly=True, samesite="strict")
    return response
