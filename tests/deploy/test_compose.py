"""docker-compose.yml: validated, raw and interpolated, against the Compose Specification's JSON
schema (compose-spec.json as vendored by check-jsonschema), plus what the farm needs of it:
each process its own credentials (the API Redis's default user and the admin token, the
workers their ACL user with worker.keys.WORKER_ACL exactly)."""

from __future__ import annotations

import copy
import json
import re

import pytest
from deploy_files import (
    COMPOSE_ENV,
    HEALTHCHECK_IN_IMAGE,
    WORKER_USER_LINE,
    compose_schema,
    interpolate,
    validator,
)

from worker.keys import WORKER_USER


# == docker-compose.yml =========================================================================
def test_compose_validates_against_the_compose_spec(compose_raw, compose):
    v = validator(compose_schema())
    for doc in (compose_raw, compose):
        errors = sorted(v.iter_errors(doc), key=lambda e: list(e.path))
        assert not errors, "\n".join(f"{list(e.path)}: {e.message}" for e in errors)


def test_compose_schema_is_strict(compose):
    """The schema does reject what docker compose would (a misspelt key, a wrong type)."""
    v = validator(compose_schema())
    bad = copy.deepcopy(compose)
    bad["services"]["worker"]["restart_policy"] = "always"
    assert list(v.iter_errors(bad))
    bad = copy.deepcopy(compose)
    bad["services"]["worker"]["healthcheck"]["test"] = {"cmd": "x"}
    assert list(v.iter_errors(bad))


def test_compose_needs_the_three_secrets(compose_raw):
    """REDIS_PASSWORD, RAYFARM_WORKER_PASSWORD and RAYFARM_ADMIN_TOKEN, each refused when
    missing with a message that names it; every other variable has a default."""
    required: set[str] = set()
    interpolate(compose_raw, COMPOSE_ENV, required)
    assert required == set(COMPOSE_ENV)
    for name in COMPOSE_ENV:
        with pytest.raises(KeyError, match=f"{name}: set {name} in .env"):
            interpolate(compose_raw, {k: v for k, v in COMPOSE_ENV.items() if k != name})


def test_compose_farm(compose):
    services = compose["services"]
    assert set(services) == {"redis", "api", "worker"}
    redis_svc, api, worker = services["redis"], services["api"], services["worker"]

    # Redis: AOF, two passwords from secrets, a named volume, healthy before the others start
    script = " ".join(redis_svc["command"])
    assert "--appendonly yes" in script and "--appendfsync everysec" in script
    assert "noeviction" in script and "/run/secrets/redis_password" in script
    assert "requirepass" in script and "/run/secrets/redis_worker_password" in script
    assert redis_svc["secrets"] == ["redis_password", "redis_worker_password"]
    assert compose["secrets"] == {
        "redis_password": {"environment": "REDIS_PASSWORD"},
        "redis_worker_password": {"environment": "RAYFARM_WORKER_PASSWORD"}}  # fmt: skip
    for name, value in COMPOSE_ENV.items():  # no secret in Redis's environment or command line
        assert name not in json.dumps(redis_svc) and value not in json.dumps(redis_svc), name
    volume = redis_svc["volumes"][0].split(":")
    assert volume[1] == "/data" and volume[0] in compose["volumes"]
    assert redis_svc["ports"] == ["127.0.0.1:6379:6379"]  # not on every interface by default
    assert redis_svc["user"] == "redis"

    # the API and the workers: one image, REDIS_URL with their own users, health checks, restarts
    assert api["image"] == worker["image"] and api["build"]["dockerfile"] == "deploy/Dockerfile"
    assert api["environment"]["REDIS_URL"] == "redis://:0123abcd@redis:6379/0"  # default user
    assert worker["environment"]["REDIS_URL"] == f"redis://{WORKER_USER}:4567cdef@redis:6379/0"
    for name, svc in (("api", api), ("worker", worker)):
        assert svc["depends_on"]["redis"]["condition"] == "service_healthy", name
        assert svc["restart"] == "unless-stopped", name
        assert svc["healthcheck"]["test"][:3] == ["CMD", "python", HEALTHCHECK_IN_IMAGE], name
    assert redis_svc["restart"] == "unless-stopped"
    assert "redis-cli ping" in redis_svc["healthcheck"]["test"][1]
    assert api["command"] == ["serve", "--host", "0.0.0.0", "--port", "8000"]
    assert api["ports"] == ["8000:8000"]
    assert api["volumes"][0].split(":")[1] == "/var/lib/rayfarm"  # the image's RAYFARM_DATA
    assert api["healthcheck"]["test"][3:] == ["api", "--ready"]

    # workers scale with --scale: nothing that only one container can have
    assert worker["command"] == ["worker"]
    for key in ("container_name", "ports", "volumes", "hostname"):
        assert key not in worker, f"worker has {key}: `--scale worker=N` would break"
    assert worker["healthcheck"]["test"][3:] == ["worker"]
    assert worker["deploy"]["resources"]["limits"]["cpus"] == "1"
    env = worker["environment"]
    lease_s, beat_s = int(env["RAYFARM_LEASE_MS"]) / 1000, float(env["RAYFARM_HEARTBEAT_S"])
    assert beat_s <= lease_s / 3
    grace = worker["stop_grace_period"]
    assert re.fullmatch(r"\d+m", grace) and int(grace[:-1]) * 60 >= lease_s


def test_compose_variables_reach_the_workers(compose_raw):
    """Workers on another machine: REDIS_HOST/REDIS_PORT point them at the Redis machine."""
    env = {**COMPOSE_ENV, "RAYFARM_WORKER_PASSWORD": "pw", "REDIS_HOST": "10.1.2.3",
           "REDIS_PORT": "6380", "RAYFARM_WORKERS": "6",
           "REDIS_PUBLISH": "10.1.2.3:6380"}  # fmt: skip
    doc = interpolate(compose_raw, env)
    want = f"redis://{WORKER_USER}:pw@10.1.2.3:6380/0"
    assert doc["services"]["worker"]["environment"]["REDIS_URL"] == want
    assert doc["services"]["worker"]["deploy"]["replicas"] == "6"
    assert doc["services"]["redis"]["ports"] == ["10.1.2.3:6380:6379"]
    # the API runs beside Redis, on the compose network, whatever the workers are told
    assert doc["services"]["api"]["environment"]["REDIS_URL"] == "redis://:0123abcd@redis:6379/0"


def test_compose_redis_creates_the_worker_user(compose_raw, compose):
    """Redis's start-up writes the workers' ACL user with worker.keys.WORKER_ACL exactly, its
    password from the secret file (never a variable of the compose file)."""
    (script,) = [a for a in compose["services"]["redis"]["command"] if "redis-server" in a]
    assert script.count("printf 'user ") == 1 and WORKER_USER_LINE in script
    line = script[script.index(WORKER_USER_LINE) :].split(">>")[0]
    assert '"$worker_password"' in line
    assert "\nworker_password=$(cat /run/secrets/redis_worker_password)\n" in script
    raw = compose_raw["services"]["redis"]["command"]
    assert "RAYFARM_WORKER_PASSWORD" not in json.dumps(raw)


def test_compose_workers_hold_no_api_secret(compose_raw, compose):
    """The workers get their own Redis user's password and nothing else: not the default user's
    password, not the admin token, no token at all, no secret files. The admin token is the
    API's alone, from .env."""
    api, worker = compose["services"]["api"], compose["services"]["worker"]
    env = worker["environment"]
    assert "secrets" not in worker and "env_file" not in worker
    assert not [k for k in env if "TOKEN" in k or k in COMPOSE_ENV and k != "REDIS_URL"]
    for name in ("REDIS_PASSWORD", "RAYFARM_ADMIN_TOKEN"):
        assert COMPOSE_ENV[name] not in json.dumps(worker), name
    assert "rf_" not in json.dumps(env)
    assert api["environment"]["RAYFARM_ADMIN_TOKEN"] == COMPOSE_ENV["RAYFARM_ADMIN_TOKEN"]
    raw = compose_raw["services"]["api"]["environment"]["RAYFARM_ADMIN_TOKEN"]
    assert raw.startswith("${RAYFARM_ADMIN_TOKEN:?set RAYFARM_ADMIN_TOKEN in .env")
    assert COMPOSE_ENV["RAYFARM_WORKER_PASSWORD"] not in json.dumps(api)
