"""The farm's commands: `rayfarm up`, `serve`, `worker`, `submit` (render lives in tracer.cli)."""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
import time
from pathlib import Path

from worker.queue import HEARTBEAT_S, LEASE_MS, MAX_DELIVERIES

from .ports import bind_error, busy_port_message
from .remote import (
    IMAGE_FORMATS,
    TOKEN_FILE_NAME,
    add_client_options,
    add_token_command,
    cmd_submit,
    cmd_token,
    submit,
    write_token_file,
)
from .remote_jobs import add_jobs_command, cmd_jobs

SECRETS = ("RAYFARM_ADMIN_TOKEN", "RAYFARM_TOKEN")  # never in a worker's environment


def add_commands(sub) -> None:
    """Add the farm's subcommands to the `rayfarm` parser."""
    up = sub.add_parser("up", help="the whole farm on this machine: Redis, API, workers")
    up.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    up.add_argument("--port", type=int, default=8000)
    up.add_argument("--host", default="127.0.0.1")
    up.add_argument("--data", default="rayfarm-data", help="folder for Redis's AOF and images")
    up.add_argument("--submit", metavar="SCENE", help="submit this scene once the farm is up")
    up.add_argument("-o", "--output", help="with --submit: download the image here when done")
    up.add_argument("--exit-when-done", action="store_true",
                    help="with --submit: stop the farm once the job is finished")  # fmt: skip
    up.add_argument("--lease-ms", type=int, default=LEASE_MS)

    serve = sub.add_parser("serve", help="the API, dashboard and assembler, against REDIS_URL")
    serve.add_argument("--port", type=int, default=8000)
    serve.add_argument("--host", default="127.0.0.1")

    w = sub.add_parser("worker", help="one worker against REDIS_URL")
    w.add_argument("--name", help="consumer name (default host-pid; NAME-1..NAME-N with --procs)")
    w.add_argument("--procs", type=int, default=1, help="tiles rendered at once, on threads "
                   "sharing one built scene (one World per host; default 1)")  # fmt: skip
    w.add_argument(
        "--lease-ms", type=int, default=int(os.environ.get("RAYFARM_LEASE_MS", LEASE_MS))
    )
    w.add_argument("--heartbeat-s", type=float,
                   default=float(os.environ.get("RAYFARM_HEARTBEAT_S", HEARTBEAT_S)))  # fmt: skip
    w.add_argument("--max-deliveries", type=int, default=MAX_DELIVERIES)

    b = sub.add_parser("bench", help="benchmarks from the source tree (bench/)")
    b.add_argument("which", choices=["accuracy"], help="accuracy: error against time, charted")
    b.add_argument("rest", nargs=argparse.REMAINDER, help="its own options (--help for them)")

    s = sub.add_parser("submit", help="upload a scene to a farm")
    s.add_argument("scene", help="scene document (.json/.yaml), .nff, or .zip")
    add_client_options(s)
    s.add_argument("--wait", action="store_true", help="show progress until the job is done")
    s.add_argument("-o", "--output", help="download the image (.png or .exr); implies --wait")
    s.add_argument("--tile-size", type=int)
    s.add_argument("--priority", type=int)
    s.add_argument("--name")
    s.add_argument("--progressive", action="store_true",
                   help="the whole image early, then sharper pass by pass (end it when it is "
                   "good enough: rayfarm jobs finish ID)")  # fmt: skip
    add_token_command(sub)
    add_jobs_command(sub)


def redis_url() -> str:
    return os.environ.get("REDIS_URL", "redis://127.0.0.1:6379/0")


# -- worker -------------------------------------------------------------------------------------
def cmd_worker(args) -> int:
    from worker.loop import WorkerConfig, run_workers
    from worker.queue import Queue

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    cfg = WorkerConfig(lease_ms=args.lease_ms, heartbeat_s=args.heartbeat_s,
                       max_deliveries=args.max_deliveries, name=args.name)  # fmt: skip
    # no command a worker sends blocks server-side, so a lease's worth of silence means a cut link
    timeout = max(5.0, 2 * args.lease_ms / 1000)
    if args.procs < 1:
        print(f"rayfarm worker: --procs must be at least 1, not {args.procs}", file=sys.stderr)
        return 2
    run_workers(Queue.from_url(redis_url(), socket_timeout=timeout), cfg, args.procs)
    return 0


# -- serve --------------------------------------------------------------------------------------
def _server(host: str, port: int, admin_token: str | None = None):
    import uvicorn
    from pydantic import SecretStr

    from service.app import create_app
    from service.settings import get_settings
    from service.timeouts import server_options

    class Server(uvicorn.Server):
        async def shutdown(self, sockets=None) -> None:
            broker = getattr(app.state, "broker", None)
            if broker is not None:  # open event streams end now (service/streams.py)
                broker.close()
            await super().shutdown(sockets)

    settings = get_settings()
    if admin_token is not None:  # rayfarm up's admin.token
        settings = settings.model_copy(update={"admin_token": SecretStr(admin_token)})
    app = create_app(settings)
    config = uvicorn.Config(
        app,
        host=host,
        port=port,
        log_level="warning",
        timeout_graceful_shutdown=2,
        **server_options(settings.header_timeout_s),  # slow clients: service/timeouts.py
    )  # open SSE streams must not hold Ctrl-C
    return Server(config)


def cmd_serve(args) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    _server(args.host, args.port).run()
    return 0


# -- up -----------------------------------------------------------------------------------------
def cmd_up(args) -> int:
    from worker.keys import WORKER_ACL, WORKER_USER
    from worker.redis_server import RedisServer

    from .supervise import Supervisor
    from .tokens import new_token

    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s %(message)s")
    if args.output and Path(args.output).suffix.lower() not in IMAGE_FORMATS:
        print(f"rayfarm up: -o must end in .png or .exr: {args.output}", file=sys.stderr)
        return 2
    busy = bind_error(args.host, args.port)  # before anything starts: nothing to stop
    if busy is not None:
        print(f"rayfarm up: {busy_port_message(args.host, args.port, busy)}", file=sys.stderr)
        return 1
    data = Path(args.data).absolute()
    data.mkdir(parents=True, exist_ok=True)
    redis_srv = None
    env = {k: v for k, v in os.environ.items() if k not in SECRETS}  # the workers'
    if "REDIS_URL" not in os.environ:
        # its own Redis: a random password for the API, and the workers' ACL user (the farm's
        # keys and commands only), as docker-compose.yml and Kubernetes set them up
        redis_srv = RedisServer(data / "redis", password=new_token(),
                                users={WORKER_USER: (new_token(), WORKER_ACL)}).start()  # fmt: skip
        os.environ["REDIS_URL"] = redis_srv.url
        env["REDIS_URL"] = redis_srv.user_url(WORKER_USER)
    os.environ.setdefault("RAYFARM_DATA", str(data / "images"))
    env.setdefault("RAYFARM_DATA", os.environ["RAYFARM_DATA"])
    token, created = _admin_token(data / TOKEN_FILE_NAME)
    server = _server(args.host, args.port, admin_token=token)
    api = threading.Thread(target=server.run, name="api", daemon=True)
    env["RAYFARM_LEASE_MS"] = str(args.lease_ms)
    # the supervisor restarts dead workers and a dead Redis, and stops them all at the end
    farm = Supervisor([sys.executable, "-m", "service.cli", "worker"], max(0, args.workers), env,
                      redis_srv)  # fmt: skip
    signal.signal(signal.SIGTERM, _interrupt)  # SIGTERM stops the farm as Ctrl-C does
    try:
        # Workers need only Redis: start them first, so they warm up while the API does, and so
        # a healthy API means every process of the farm exists.
        farm.start()
        api.start()
        base = f"http://{args.host}:{args.port}"
        if not _wait_healthy(base, api, timeout=30):
            busy = bind_error(args.host, args.port)  # taken since the check, or another error
            why = (busy_port_message(args.host, args.port, busy) if busy else
                   "no answer on /healthz in 30 s" if api.is_alive() else "see above")  # fmt: skip
            print(f"rayfarm up: the API did not start on {args.host}:{args.port}: {why}",
                  file=sys.stderr)  # fmt: skip
            return 1
        where = "REDIS_URL"
        if redis_srv is not None:
            where = f"Redis {redis_srv.address} (data in {data / 'redis'})"
        print(f"rayfarm is up: dashboard {base}/  ({len(farm.slots)} workers, {where})", flush=True)
        if created:
            print(f"admin token (shown once; kept in {data / TOKEN_FILE_NAME}, mode 0600):\n"
                  f"  {token}", flush=True)  # fmt: skip
        else:
            print(f"admin token: in {data / TOKEN_FILE_NAME}", flush=True)
        if args.submit:
            out = Path(args.output) if args.output else None
            code = submit(args.submit, base, token=token, wait=True, output=out)
            if args.exit_when_done:
                return code
        print("Press Ctrl-C to stop.", flush=True)
        threading.Event().wait()
    except KeyboardInterrupt:
        pass
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):  # stopping: a second signal cannot cut it
            signal.signal(sig, signal.SIG_IGN)
        print("stopping the farm...", file=sys.stderr, flush=True)
        server.should_exit = True
        if api.ident:
            api.join(timeout=10)
        farm.stop()  # the workers finish their tiles, then Redis stops
    return 0


def _admin_token(path: Path) -> tuple[str, bool]:
    """The farm's admin token from its data folder, made there (0600) on first start; and
    whether it was made now. The API registers it (as RAYFARM_ADMIN_TOKEN would)."""
    from .tokens import new_token

    try:
        token = path.read_text(encoding="utf-8").strip()
        if len(token) >= 32:
            return token, False
    except FileNotFoundError:
        pass
    token = new_token()
    write_token_file(path, token)
    return token, True


def _interrupt(*_args) -> None:
    raise KeyboardInterrupt


def _wait_healthy(base: str, api: threading.Thread, timeout: float) -> bool:
    """Whether our API (its thread still running: uvicorn's ends when it cannot bind) answered
    /healthz 200 within `timeout` seconds."""
    import httpx

    end = time.monotonic() + timeout
    while time.monotonic() < end and api.is_alive():
        try:
            if httpx.get(f"{base}/api/v1/healthz", timeout=2).status_code == 200:
                return api.is_alive()
        except httpx.HTTPError:
            pass
        time.sleep(0.1)
    return False


def cmd_bench(args) -> int:
    """Run bench/<which>.py's main from the source tree (bench/ is not installed)."""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "bench" / f"{args.which}.py"
    if not path.exists():
        print(f"rayfarm: {path} not found (benchmarks run from a source checkout)",
              file=sys.stderr)  # fmt: skip
        return 2
    sys.path.insert(0, str(path.parent))
    spec = importlib.util.spec_from_file_location(f"bench_{args.which}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return int(module.main(args.rest) or 0)


COMMANDS = {"up": cmd_up, "serve": cmd_serve, "worker": cmd_worker, "submit": cmd_submit,
            "token": cmd_token, "jobs": cmd_jobs, "bench": cmd_bench}  # fmt: skip


def _version() -> str:
    """The installed distribution's version (pyproject.toml's, through its metadata)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("rayfarm")
    except PackageNotFoundError:  # a source tree on sys.path that was never pip-installed
        return "unknown (not installed: pip install -e .)"


def main(argv: list[str] | None = None) -> int:
    """The `rayfarm` console script: render (tracer.cli) and the farm's commands."""
    from tracer.cli import add_convert_command, add_render_command, cmd_convert, cmd_render

    parser = argparse.ArgumentParser(prog="rayfarm", description="A render farm for a Whitted "
                                     "ray tracer.")  # fmt: skip
    parser.add_argument("--version", action="version", version=f"rayfarm {_version()}")
    sub = parser.add_subparsers(dest="command", required=True)
    add_render_command(sub)
    add_convert_command(sub)
    add_commands(sub)
    args = parser.parse_args(argv)
    local = {"render": cmd_render, "convert": cmd_convert}
    main_pid = os.getpid()

    def on_sigint(_sig, _frame) -> None:
        if os.getpid() == main_pid:  # not in render's forked pool: the parent stops it
            raise KeyboardInterrupt

    signal.signal(signal.SIGINT, on_sigint)
    try:
        return (local.get(args.command) or COMMANDS[args.command])(args)
    except KeyboardInterrupt:  # Ctrl-C: one line, no traceback (submit says what goes on)
        print(f"rayfarm {args.command}: interrupted", file=sys.stderr, flush=True)
        return 130


if __name__ == "__main__":
    sys.exit(main())
