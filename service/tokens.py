"""The API's tokens and sign-in sessions in Redis: who may call the API, as which role.

Keys (prefix `rfauth:`, outside the workers' `rf:*` ACL pattern, so a worker's Redis user cannot
read them):

    rfauth:tokens          HASH    token name → sha256 hex of the token
    rfauth:token:{sha}     HASH    name, role, created_at, last_used (epoch s); the record of
                                   the token whose sha256 is {sha}: no record, no access
    rfauth:session:{sha}   STRING  the token sha a dashboard session (its cookie's sha256) acts
                                   for, with a TTL of the session's life

A token is `rf_` + 43 URL-safe characters (256 random bits, `secrets.token_urlsafe(32)`), shown
once when it is created; Redis holds only its sha256, so a copy of Redis (a backup, an AOF file)
gives nobody a token. A presented token is hashed, its record read by that hash, and the stored
hash compared with `hmac.compare_digest`. Revoking a token deletes its record: its sessions
(which point at the record) end with it.
"""

from __future__ import annotations

import hashlib
import hmac
import re
import secrets
import time
from dataclasses import dataclass
from enum import StrEnum

import redis

K_TOKENS = "rfauth:tokens"
PREFIX = "rf_"
NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")  # a token's name: a user's identity
# what lookup hashes: new_token's (rf_ + 43), or a configured one (RAYFARM_ADMIN_TOKEN, >= 32)
TOKEN = re.compile(r"[\x21-\x7e]{16,512}")
ADMIN_NAME = "admin"  # the token rayfarm up and RAYFARM_ADMIN_TOKEN make
USED_EVERY_S = 60.0  # last_used (and a session's TTL) is written at most this often


class Role(StrEnum):
    USER = "user"  # submits jobs; sees and acts on its own jobs only
    ADMIN = "admin"  # every job, the workers, the tokens


@dataclass(frozen=True)
class Principal:
    """Who is calling: the token's name (a job's `owner`) and role."""

    name: str
    role: Role
    token_sha: str

    @property
    def admin(self) -> bool:
        return self.role == Role.ADMIN


def k_token(sha: str) -> str:
    return f"rfauth:token:{sha}"


def k_session(sha: str) -> str:
    return f"rfauth:session:{sha}"


def sha256(secret: str) -> str:
    return hashlib.sha256(secret.encode()).hexdigest()


def new_token() -> str:
    return PREFIX + secrets.token_urlsafe(32)


def valid_name(name: str) -> bool:
    return NAME.fullmatch(name) is not None


class NameTaken(Exception):
    """A token of that name exists already (revoke it first)."""


def _s(x) -> str:
    return x.decode() if isinstance(x, bytes) else str(x)


class TokenStore:
    """Tokens and sessions on the API's Redis client."""

    def __init__(self, client: redis.Redis) -> None:
        self.r = client

    # -- tokens -------------------------------------------------------------------------------
    def create(self, name: str, role: Role, token: str | None = None, *, replace: bool = False
               ) -> str:  # fmt: skip
        """Store a token named `name` (a new random one unless given) and return it. A name in
        use raises NameTaken, unless `replace`, which revokes the old token first (rotation)."""
        if not valid_name(name):
            raise ValueError(f"not a token name: {name!r}")
        token = token or new_token()
        sha = sha256(token)
        record = {"name": name, "role": Role(role).value, "created_at": repr(time.time()),
                  "last_used": "", "sha": sha}  # fmt: skip

        def write(pipe: redis.client.Pipeline) -> None:
            old = pipe.hget(K_TOKENS, name)
            if old is not None and not replace:
                raise NameTaken(name)
            pipe.multi()
            if old is not None:
                pipe.delete(k_token(_s(old)))
            pipe.hset(K_TOKENS, name, sha)
            pipe.hset(k_token(sha), mapping=record)

        self.r.transaction(write, K_TOKENS)
        return token

    def ensure(self, name: str, role: Role, token: str) -> bool:
        """Make `token` the token named `name` (a configured token, say RAYFARM_ADMIN_TOKEN).
        False if it already was."""
        sha = _s(self.r.hget(K_TOKENS, name) or b"")
        if sha and hmac.compare_digest(sha, sha256(token)) and self.r.exists(k_token(sha)):
            return False
        self.create(name, role, token, replace=True)
        return True

    def revoke(self, name: str) -> bool:
        """Delete the token named `name` (its sessions end with it). False if there is none."""
        sha = self.r.hget(K_TOKENS, name) if valid_name(name) else None
        if sha is None:
            return False
        p = self.r.pipeline(transaction=True)
        p.delete(k_token(_s(sha)))
        p.hdel(K_TOKENS, name)
        p.execute()
        return True

    def list(self) -> list[dict]:
        """Every token's name, role, created_at and last_used (never the token), by name."""
        shas = {_s(n): _s(sha) for n, sha in self.r.hgetall(K_TOKENS).items()}
        p = self.r.pipeline(transaction=False)
        for name in sorted(shas):
            p.hmget(k_token(shas[name]), ["name", "role", "created_at", "last_used"])
        out = []
        for fields in p.execute():
            if fields[0] is None:
                continue
            name, role, created, used = (_s(f) if f is not None else "" for f in fields)
            out.append({"name": name, "role": role, "created_at": float(created or 0) or None,
                        "last_used": float(used) if used else None})  # fmt: skip
        return out

    def lookup(self, token: str) -> Principal | None:
        """The principal a presented token stands for, or None (unknown, revoked, malformed)."""
        if TOKEN.fullmatch(token) is None:
            return None
        return self._by_sha(sha256(token))

    def _by_sha(self, sha: str) -> Principal | None:
        name, role, stored, used = self.r.hmget(k_token(sha), ["name", "role", "sha", "last_used"])
        if name is None or stored is None or not hmac.compare_digest(_s(stored), sha):
            return None
        now = time.time()
        if not used or now - float(used) > USED_EVERY_S:
            self.r.hset(k_token(sha), "last_used", repr(now))
        try:
            return Principal(_s(name), Role(_s(role)), sha)
        except ValueError:
            return None

    # -- dashboard sessions -------------------------------------------------------------------
    def open_session(self, principal: Principal, ttl_s: float) -> str:
        """A new session for the principal's token; returns the cookie's value."""
        session = secrets.token_urlsafe(32)
        self.r.set(k_session(sha256(session)), principal.token_sha, px=int(ttl_s * 1000))
        return session

    def session(self, session: str, ttl_s: float) -> Principal | None:
        """The principal of a session cookie's value, or None (unknown, expired, its token
        revoked). A session in use lives on: its TTL is renewed."""
        if not session or len(session) > 64:
            return None
        key = k_session(sha256(session))
        sha = self.r.get(key)
        if sha is None:
            return None
        principal = self._by_sha(_s(sha))
        if principal is None:
            self.r.delete(key)
            return None
        left = self.r.pttl(key)
        if 0 <= left < (ttl_s - USED_EVERY_S) * 1000:
            self.r.pexpire(key, int(ttl_s * 1000))
        return principal

    def close_session(self, session: str) -> None:
        if session and len(session) <= 64:
            self.r.delete(k_session(sha256(session)))
