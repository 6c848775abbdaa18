"""Redis's start-up scripts of docker-compose.yml and deploy/k8s/redis.yaml, run by sh on fake
secrets, then the redis-server they exec: the config file they write is one Redis takes, with
the rules meant (the workers' ACL user, no password on a command line)."""

from __future__ import annotations

import os
import re
import shlex
import socket
import subprocess
import time
from pathlib import Path

import pytest
import redis
from deploy_files import (
    COMPOSE_ENV,
    by_kind,
    containers,
    env_of,
    healthcheck,
)

from worker.keys import WORKER_ACL, WORKER_USER


# == the Redis start-up scripts, run ==============================================================
def redis_startup(where: str, compose: dict, manifests: list[dict], tmp: Path):
    """The shell script that starts Redis in docker-compose.yml or deploy/k8s/redis.yaml, the
    environment and secret files it reads, and the URLs the API and the workers get, all for a
    run on this machine: /run/secrets, /tmp and /data moved into `tmp`."""
    secrets_dir = tmp / "secrets"
    secrets_dir.mkdir()
    if where == "compose":
        svc = compose["services"]["redis"]
        assert svc["command"][:2] == ["sh", "-c"]
        script, env = svc["command"][2], {}
        for name in svc["secrets"]:  # each file holds the .env variable the secret names
            var = compose["secrets"][name]["environment"]
            (secrets_dir / name).write_text(COMPOSE_ENV[var])
        passwords = COMPOSE_ENV["REDIS_PASSWORD"], COMPOSE_ENV["RAYFARM_WORKER_PASSWORD"]
        urls = {s: compose["services"][s]["environment"]["REDIS_URL"] for s in ("api", "worker")}
    else:
        (c,) = containers(by_kind(manifests, "StatefulSet", "rayfarm-redis"))
        assert c["command"] == ["sh", "-c"]
        (script,) = c["args"]
        passwords = "k8s-default-0123", "k8s-worker-4567"
        values = dict(zip(("REDIS_PASSWORD", "RAYFARM_WORKER_PASSWORD"), passwords, strict=True))
        env = {e["name"]: values[e["name"]] for e in c["env"]}
        urls = {}
        for name in ("rayfarm-api", "rayfarm-worker"):
            (pc,) = containers(by_kind(manifests, "Deployment", name))
            url = env_of(pc)["REDIS_URL"]["value"]
            expanded = re.sub(r"\$\((\w+)\)", lambda m: values[m[1]], url)  # as Kubernetes does
            urls[name.removeprefix("rayfarm-")] = expanded
    moved = {"/run/secrets/": f"{secrets_dir}/", "/tmp/": f"{tmp}/", "--dir /data": f"--dir {tmp}"}
    script = re.sub("|".join(map(re.escape, moved)), lambda m: moved[m[0]], script)
    return script, env, passwords, urls


@pytest.mark.parametrize("where", ["compose", "k8s"])
def test_redis_startup_script_makes_the_worker_user(where, compose, manifests, tmp_path):
    """The start-up script itself, run by sh with fake secrets, then the redis-server it execs
    on the config file it wrote (a validator cannot tell a config file Redis refuses): the
    default user is the API's, the workers' user logs in with the URL the workers get, may do
    the tile protocol's work on rf:* and may neither flush the farm nor read the API's tokens;
    no password on Redis's command line or in its environment."""
    from worker.queue import Queue
    from worker.redis_server import die_with_parent, find_redis_server, free_port

    script, env, (password, worker_password), urls = redis_startup(
        where, compose, manifests, tmp_path
    )
    port = free_port()
    start = f"exec redis-server {tmp_path}/redis-auth.conf"
    assert script.count(start) == 1
    script = script.replace(start, f"exec {shlex.quote(find_redis_server())} "
                            f"{tmp_path}/redis-auth.conf --port {port} --bind 127.0.0.1 "
                            f"--logfile {tmp_path}/redis.log")  # fmt: skip
    base = {k: v for k, v in os.environ.items() if k in ("PATH", "LANG")}
    proc = subprocess.Popen(["sh", "-c", script], env={**base, **env}, cwd=tmp_path,
                            preexec_fn=die_with_parent())  # fmt: skip
    clients = []

    def local(url: str) -> str:  # the URL as given, to this machine's server
        return re.sub(r"@[^/@]+/", f"@127.0.0.1:{port}/", url)

    def connect(url: str) -> redis.Redis:
        clients.append(redis.Redis.from_url(local(url), socket_timeout=5))
        return clients[-1]

    try:
        admin = connect(urls["api"])
        for _ in range(500):  # the start-up, not a timing: at most 10 s
            assert proc.poll() is None, (tmp_path / "redis.log").read_text(errors="replace")
            try:
                admin.ping()
                break
            except redis.ConnectionError:
                time.sleep(0.02)
        conf = tmp_path / "redis-auth.conf"
        assert conf.stat().st_mode & 0o777 == 0o600
        user_line = f'user {WORKER_USER} reset on ">{worker_password}" {WORKER_ACL}\n'
        assert conf.read_text() == f'requirepass "{password}"\n' + user_line
        for what in ("cmdline", "environ"):
            raw = Path(f"/proc/{proc.pid}/{what}").read_bytes()
            assert password.encode() not in raw and worker_password.encode() not in raw, what
            assert b"redis-server" in raw or what == "environ"
        assert admin.acl_whoami() == "default" and admin.hget("rfauth:tokens", "x") is None

        worker = connect(urls["worker"])  # (ACL WHOAMI is one of the commands it may not run)
        assert worker.ping() and f"user {WORKER_USER} on " in admin.acl_list()[1]
        assert worker.xadd("rf:x", {"tile": "1"}) and worker.xlen("rf:x") == 1
        for forbidden in (lambda: worker.flushall(), lambda: worker.get("rfauth:tokens"),
                          lambda: worker.hgetall("rfauth:tokens"), lambda: worker.keys("*"),
                          lambda: worker.config_get("requirepass")):  # fmt: skip
            with pytest.raises(redis.exceptions.NoPermissionError):
                forbidden()
        with pytest.raises(redis.exceptions.AuthenticationError):
            connect(urls["worker"].replace(worker_password, "wrong")).ping()
        # the workers' health check (deploy/healthcheck.py) runs as that user too
        Queue(admin).heartbeat(f"{socket.gethostname()}-4242", {"current": ""}, ttl_s=30)
        rc, out = healthcheck("worker", "--ready", url=local(urls["worker"]))
        assert rc == 0 and "alive" in out, out
    finally:
        for client in clients:
            client.close()
        proc.terminate()
        proc.wait(10)


@pytest.mark.parametrize("where", ["compose", "k8s"])
def test_redis_startup_script_refuses_an_empty_password(where, compose, manifests, tmp_path):
    """An empty (or unreadable) secret stops the script with a message naming it, instead of a
    Redis with `requirepass ""` (no password at all) or a workers' user with an empty one."""
    for n, blank in enumerate(("default", "worker")):
        tmp = tmp_path / blank
        tmp.mkdir()
        script, env, _, _ = redis_startup(where, compose, manifests, tmp)
        if where == "compose":
            name = {"default": "redis_password", "worker": "redis_worker_password"}[blank]
            (tmp / "secrets" / name).write_text("")
            said = f"the secret {name} is empty"
        else:
            var = ("REDIS_PASSWORD", "RAYFARM_WORKER_PASSWORD")[n]
            env[var] = ""
            said = f"key {('password', 'worker-password')[n]} is empty"
        script = script.replace(f"exec redis-server {tmp}/redis-auth.conf", "exec true")
        res = subprocess.run(["sh", "-c", script], env={"PATH": os.environ["PATH"], **env},
                             capture_output=True, text=True, timeout=30)  # fmt: skip
        assert res.returncode == 1 and said in res.stderr, (blank, res.stderr)
        assert not (tmp / "redis-auth.conf").exists(), blank  # checked before anything is written
