"""Who may call the API: the token (or dashboard session) of each request, its role, and the
cross-site check on requests that change state.

- `Authorization: Bearer TOKEN` (scripts, the CLI, Prometheus), or the dashboard's session
  cookie (COOKIE: HttpOnly, SameSite=Strict, set by POST /api/v1/session). Neither, or an unknown
  or revoked one: 401 with `WWW-Authenticate: Bearer`.
- A request that changes state (POST, PUT, PATCH, DELETE) whose `Origin` is not this server (the
  Host it was sent to, or one of the settings' trusted_origins) is refused with a 403, however it
  is authenticated; one made with the session cookie must also show that it comes from this
  site (an `Origin`, else `Sec-Fetch-Site: same-origin`, else a `Referer` of this server). A
  browser sends one of them with every such request; a form or script on another site cannot
  pass the check, and SameSite=Strict keeps it from sending the cookie in the first place.
- Roles: a `user` sees and acts on its own jobs only (another's answers 404, as if it did not
  exist); an `admin` sees every job, the workers and the tokens (a user asking for those: 403).
"""

from __future__ import annotations

from typing import Annotated
from urllib.parse import urlsplit

import redis
from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from .errors import ApiError, job_or_404, not_found
from .settings import Settings
from .tokens import Principal, TokenStore

COOKIE = "rf_session"
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
DEFAULT_PORTS = {"http": "80", "https": "443"}


def unauthorized(msg: str) -> ApiError:
    return ApiError(401, msg, [{"loc": "header.Authorization", "msg": msg}],
                    headers={"WWW-Authenticate": 'Bearer realm="rayfarm"'})  # fmt: skip


def forbidden(msg: str, loc: str = "header.Authorization") -> ApiError:
    return ApiError(403, msg, [{"loc": loc, "msg": msg}])


def _netloc(url: str) -> str | None:
    """scheme://host[:port] as 'host:port' (default ports dropped), lower case; None if it is
    not such a URL (the opaque origin 'null', say)."""
    try:
        parts = urlsplit(url)
        port = parts.port
    except ValueError:
        return None
    if parts.scheme not in DEFAULT_PORTS or not parts.hostname:
        return None
    host = parts.hostname.lower()
    host = f"[{host}]" if ":" in host else host
    if port is None or str(port) == DEFAULT_PORTS[parts.scheme]:
        return host
    return f"{host}:{port}"


def _this_site(request: Request, settings: Settings) -> set[str]:
    """The 'host[:port]' forms this server is reached by: its Host header (with and without a
    default port) and the trusted origins."""
    host = request.headers.get("host", "").lower()
    sites = {host}
    for port in DEFAULT_PORTS.values():
        if host.endswith(f":{port}"):
            sites.add(host[: -len(port) - 1])
    for origin in settings.trusted_origins:
        if (site := _netloc(origin)) is not None:
            sites.add(site)
    return sites


def check_same_site(request: Request, settings: Settings, cookie: bool) -> None:
    """The 403 for a state change from another site (see the module's docstring)."""
    if request.method in SAFE_METHODS:
        return
    sites = _this_site(request, settings)
    origin = request.headers.get("origin")
    if origin is not None:
        if _netloc(origin) not in sites:
            raise forbidden(f"cross-site request refused: Origin {origin[:100]!r} is not this "
                            "server", "header.Origin")  # fmt: skip
        return
    if not cookie:
        return  # a script's bearer token: a browser on another site cannot send one
    fetch_site = request.headers.get("sec-fetch-site")
    if fetch_site is not None:
        if fetch_site != "same-origin":
            raise forbidden(f"cross-site request refused: Sec-Fetch-Site {fetch_site[:40]!r}",
                            "header.Sec-Fetch-Site")  # fmt: skip
        return
    referer = request.headers.get("referer")
    if referer is None or _netloc(referer) not in sites:
        msg = (
            "a request made with the session cookie must show where it comes from (Origin); "
            "scripts send Authorization: Bearer TOKEN"
        )
        raise forbidden(msg, "header.Origin")


def get_tokens(request: Request) -> TokenStore:
    return request.app.state.tokens


# for the OpenAPI document (/docs' "Authorize" button); the header is read below, as it came
BEARER = HTTPBearer(auto_error=False, description="a token: rayfarm token create")
BearerDep = Annotated[HTTPAuthorizationCredentials | None, Depends(BEARER)]


def authenticate(request: Request, _bearer: BearerDep) -> Principal:
    """The request's principal from its bearer token, else its session cookie; else a 401
    (a 503 while Redis, which holds the tokens, is unreachable). A sync dependency: FastAPI
    runs it in a worker thread."""
    try:
        return _authenticate(request)
    except redis.RedisError as exc:
        raise ApiError(503, f"cannot check the token: Redis is unreachable ({exc})") from None


def _authenticate(request: Request) -> Principal:
    settings: Settings = request.app.state.settings
    store = get_tokens(request)
    header = request.headers.get("authorization")
    if header is not None:
        scheme, _, token = header.strip().partition(" ")
        if scheme.lower() != "bearer" or not token.strip():
            raise unauthorized("the Authorization header must be 'Bearer TOKEN'")
        principal = store.lookup(token.strip())
        if principal is None:
            raise unauthorized("unknown or revoked token")
        check_same_site(request, settings, cookie=False)
        return principal
    session = request.cookies.get(COOKIE)
    if session:
        principal = store.session(session, settings.session_ttl_s)
        if principal is None:
            raise unauthorized("the session has ended (expired, signed out, or its token "
                               "revoked): sign in again")  # fmt: skip
        check_same_site(request, settings, cookie=True)
        return principal
    raise unauthorized("this API needs a token: send Authorization: Bearer TOKEN "
                       "(rayfarm token create, or the admin.token of rayfarm up)")  # fmt: skip


PrincipalDep = Annotated[Principal, Depends(authenticate)]


def require_admin(principal: PrincipalDep) -> Principal:
    if not principal.admin:
        raise forbidden(f"token {principal.name!r} is a user's: this needs an admin token")
    return principal


AdminDep = Annotated[Principal, Depends(require_admin)]


def owned_job(queue, job_id: str, principal: Principal) -> dict:
    """The job's record if the principal may see it (its owner, or an admin), else the 404 an
    unknown job gets: a user cannot tell another's job from none."""
    rec = job_or_404(queue, job_id)
    if not principal.admin and rec.get("owner") != principal.name:
        raise not_found("job", job_id)
    return rec
