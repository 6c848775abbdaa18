"""A whole farm on this machine for the benchmarks: a private Redis, the API (uvicorn in a
thread of this process, assembler included) and N worker processes (`python -m service.cli
worker`), all stopped on exit."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from worker.redis_server import RedisServer, free_port  # noqa: E402

RAYFARM = [sys.executable, "-m", "service.cli"]


@contextlib.contextmanager
def local_farm(data: Path, workers: int) -> Iterator[tuple[RedisServer, str, dict[str, str]]]:
    """(the Redis server, the API's base URL .../api/v1, the admin token's Authorization
    header), with `workers` workers polling."""
    import uvicorn
    from pydantic import SecretStr

    from service.tokens import new_token

    with RedisServer(data / "redis") as srv:
        env = {**os.environ, "REDIS_URL": srv.url, "RAYFARM_DATA": str(data / "images")}
        os.environ.update({"REDIS_URL": srv.url, "RAYFARM_DATA": env["RAYFARM_DATA"]})
        from service.app import create_app
        from service.settings import Settings

        port = free_port()
        token = new_token()
        settings = Settings.from_env().model_copy(update={"admin_token": SecretStr(token)})
        auth = {"Authorization": f"Bearer {token}"}
        server = uvicorn.Server(uvicorn.Config(create_app(settings), host="127.0.0.1",
                                               port=port, log_level="warning",
                                               timeout_graceful_shutdown=2))  # fmt: skip
        api = threading.Thread(target=server.run, daemon=True)
        api.start()
        base = f"http://127.0.0.1:{port}/api/v1"
        deadline = time.monotonic() + 60
        while True:
            try:
                if httpx.get(f"{base}/session", headers=auth, timeout=1).status_code == 200:
                    break  # up, and its admin token registered
            except httpx.HTTPError:
                if time.monotonic() > deadline:
                    raise RuntimeError(f"the API did not start on {base}") from None
                time.sleep(0.25)  # gentle: the API shares the cores with the workers
        procs = [subprocess.Popen([*RAYFARM, "worker"], env=env, stderr=subprocess.DEVNULL)
                 for _ in range(workers)]  # fmt: skip
        try:
            time.sleep(1.0)  # workers up and polling
            yield srv, base, auth
        finally:
            for p in procs:
                p.terminate()
            for p in procs:
                p.wait(timeout=60)
            server.should_exit = True
            api.join(timeout=10)
