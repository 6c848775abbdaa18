"""Container health checks for rayfarm's one image: the worker's from its heartbeat in Redis, the
API's from its /healthz. Exit status 0 = healthy, 1 = not; one line on stdout says why.

    python healthcheck.py worker [--ready] [--name ID] [--max-tile-s S]
    python healthcheck.py api [--ready] [--url URL]
    python healthcheck.py auto        # the role from PID 1's command line (Docker HEALTHCHECK)

worker: the worker writes `rf:worker:{id}:alive` with a TTL of 3 heartbeats from a thread of its
own (worker/queue.py documents the keys), so the key's presence says the process runs and talks
to Redis. The id is --name, else $RAYFARM_WORKER_NAME, else any `<hostname>-<pid>` (the worker's
default id) with a live key. A liveness check passes when Redis itself is unreachable: restarting
workers does not bring Redis back, and their leases outlive a short outage. `--ready` fails then.
`--max-tile-s S` also fails a worker whose heartbeat goes on but which has shown the same tile and
the same count of finished tiles for more than S seconds (a render that never ends), remembered
between runs in a small file in the temp folder.

api: liveness is "the HTTP server answers" (a 503 from /healthz, i.e. Redis down, still passes);
`--ready` needs the 200 that says Redis is reachable.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path

import redis
from redis.backoff import NoBackoff
from redis.retry import Retry

from worker.queue import K_WORKERS, k_alive, k_worker

RECENT_S = 3600  # workers seen in the last hour are candidates for "this host's worker"
TIMEOUT_S = 3.0


def _s(x) -> str:
    return x.decode() if isinstance(x, bytes) else str(x)


def check_worker(
    url: str, name: str | None, ready: bool, max_tile_s: float, state_dir: Path
) -> tuple[bool, str]:
    client = redis.Redis.from_url(  # one try: the probe's own period is the retry
        url, socket_timeout=TIMEOUT_S, socket_connect_timeout=TIMEOUT_S, retry=Retry(NoBackoff(), 0)
    )
    try:
        if name:
            ids = [name]
        else:
            prefix = f"{socket.gethostname()}-"
            since = int((time.time() - RECENT_S) * 1000)
            ids = [w for w in map(_s, client.zrangebyscore(K_WORKERS, since, "+inf"))
                   if w.startswith(prefix)]  # fmt: skip
        live = [w for w in ids if client.exists(k_alive(w))]
        if not live:
            who = name or f"{socket.gethostname()}-<pid>"
            return False, f"no heartbeat from worker {who}: its alive key is gone"
        wid = live[0]
        info = {_s(k): _s(v) for k, v in client.hgetall(k_worker(wid)).items()}
    except redis.RedisError as exc:
        if ready:
            return False, f"Redis unreachable: {exc}"
        return True, f"Redis unreachable ({exc}); not the worker's fault, not failing liveness"
    finally:
        client.close()
    current, done = info.get("current", ""), info.get("tiles_done", "0")
    if max_tile_s > 0:
        stuck = _stuck_for(state_dir / f"rayfarm-health-{wid}.json", current, done)
        if stuck > max_tile_s:
            return False, f"worker {wid} has been on tile {current} for {stuck:.0f} s"
    return True, f"worker {wid} alive (tile {current or 'none'}, {done} done)"


def _stuck_for(state: Path, current: str, done: str) -> float:
    """Seconds the worker has shown this same (tile, tiles done); 0 when it moved on or idles."""
    now = time.time()
    try:
        prev = json.loads(state.read_text())
    except (OSError, ValueError):
        prev = {}
    if current and prev.get("current") == current and prev.get("done") == done:
        return now - float(prev.get("since", now))
    try:
        state.write_text(json.dumps({"current": current, "done": done, "since": now}))
    except OSError:
        pass  # a read-only temp folder only costs the stuck-tile check
    return 0.0


def check_api(url: str, ready: bool) -> tuple[bool, str]:
    try:
        with urllib.request.urlopen(url, timeout=TIMEOUT_S) as resp:
            return True, f"{url}: {resp.status}"
    except urllib.error.HTTPError as exc:  # the server answered, with an error status
        if ready or exc.code != 503:
            return False, f"{url}: {exc.code}"
        return True, f"{url}: 503 (Redis unreachable); the API itself answers"
    except (urllib.error.URLError, OSError) as exc:
        return False, f"{url}: {exc}"


def role_from_pid1(cmdline: Path = Path("/proc/1/cmdline")) -> tuple[str | None, int]:
    """('api' | 'worker' | None, port) from the container's main command line."""
    try:
        args = cmdline.read_bytes().decode(errors="replace").split("\0")
    except OSError:
        return None, 8000
    port = 8000
    if "--port" in args[:-1]:
        try:
            port = int(args[args.index("--port") + 1])
        except ValueError:
            pass
    if "worker" in args:
        return "worker", port
    if "serve" in args or "up" in args:
        return "api", port
    return None, port


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("role", choices=("worker", "api", "auto"))
    ap.add_argument("--ready", action="store_true", help="readiness: Redis must answer too")
    ap.add_argument("--name", default=os.environ.get("RAYFARM_WORKER_NAME") or None)
    ap.add_argument("--max-tile-s", type=float,
                    default=float(os.environ.get("RAYFARM_MAX_TILE_S") or 0))  # fmt: skip
    ap.add_argument("--url", help="api: the health URL (default http://127.0.0.1:PORT/healthz)")
    ap.add_argument("--port", type=int, help="api: the port (default from PID 1, else 8000)")
    ap.add_argument("--state-dir", type=Path, default=Path(tempfile.gettempdir()))
    args = ap.parse_args(argv)
    role, port = args.role, args.port
    if role == "auto":
        role, pid1_port = role_from_pid1()
        port = port or pid1_port
        if role is None:
            print("cannot tell from PID 1 whether this container is the api or a worker")
            return 1
    if role == "worker":
        url = os.environ.get("REDIS_URL", "redis://127.0.0.1:6379/0")
        ok, why = check_worker(url, args.name, args.ready, args.max_tile_s, args.state_dir)
    else:
        ok, why = check_api(args.url or f"http://127.0.0.1:{port or 8000}/healthz", args.ready)
    print(("ok: " if ok else "unhealthy: ") + why)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
