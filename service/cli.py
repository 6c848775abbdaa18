"""The farm's commands: `rayfarm up`, `serve`, `worker`, `submit` (render lives in tracer.cli)."""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys
import threading
import time
from pathlib import Path

from worker.queue import FINISHED, HEARTBEAT_S, LEASE_MS, MAX_DELIVERIES

DEFAULT_SERVER = "http://127.0.0.1:8000"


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
    w.add_argument("--name", help="consumer name (default host-pid)")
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
    s.add_argument("--server", default=os.environ.get("RAYFARM_SERVER", DEFAULT_SERVER))
    s.add_argument("--wait", action="store_true", help="show progress until the job is done")
    s.add_argument("-o", "--output", help="download the image (.png or .exr); implies --wait")
    s.add_argument("--tile-size", type=int)
    s.add_argument("--priority", type=int)
    s.add_argument("--name")


def redis_url() -> str:
    return os.environ.get("REDIS_URL", "redis://127.0.0.1:6379/0")


# -- worker -------------------------------------------------------------------------------------
def cmd_worker(args) -> int:
    from worker.loop import Worker, WorkerConfig
    from worker.queue import Queue

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    cfg = WorkerConfig(lease_ms=args.lease_ms, heartbeat_s=args.heartbeat_s,
                       max_deliveries=args.max_deliveries, name=args.name)  # fmt: skip
    # no command a worker sends blocks server-side, so a lease's worth of silence means a cut link
    timeout = max(5.0, 2 * args.lease_ms / 1000)
    worker = Worker(Queue.from_url(redis_url(), socket_timeout=timeout), cfg)
    worker.install_signal_handlers()
    worker.run()
    return 0


# -- serve --------------------------------------------------------------------------------------
def _server(host: str, port: int):
    import uvicorn

    from service.app import create_app
    from service.settings import get_settings
    from service.timeouts import server_options

    settings = get_settings()
    config = uvicorn.Config(
        create_app(settings),
        host=host,
        port=port,
        log_level="warning",
        timeout_graceful_shutdown=2,
        **server_options(settings.header_timeout_s),  # slow clients: service/timeouts.py
    )  # open SSE streams must not hold Ctrl-C
    return uvicorn.Server(config)


def cmd_serve(args) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    _server(args.host, args.port).run()
    return 0


# -- up -----------------------------------------------------------------------------------------
def cmd_up(args) -> int:
    from worker.redis_server import RedisServer

    from .supervise import Supervisor

    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s %(message)s")
    data = Path(args.data).absolute()
    data.mkdir(parents=True, exist_ok=True)
    redis_srv = None
    if "REDIS_URL" not in os.environ:
        redis_srv = RedisServer(data / "redis").start()
        os.environ["REDIS_URL"] = redis_srv.url
    os.environ.setdefault("RAYFARM_DATA", str(data / "images"))
    server = _server(args.host, args.port)
    api = threading.Thread(target=server.run, name="api", daemon=True)
    env = {**os.environ, "RAYFARM_LEASE_MS": str(args.lease_ms)}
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
        _wait_healthy(base, timeout=30)
        where = f"Redis {redis_srv.url} (data in {data / 'redis'})" if redis_srv else "REDIS_URL"
        print(f"rayfarm is up: dashboard {base}/  ({len(farm.slots)} workers, {where})", flush=True)
        if args.submit:
            out = Path(args.output) if args.output else None
            code = submit(args.submit, base, wait=True, output=out)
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


def _interrupt(*_args) -> None:
    raise KeyboardInterrupt


def _wait_healthy(base: str, timeout: float) -> None:
    import httpx

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            if httpx.get(f"{base}/api/v1/healthz", timeout=2).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.1)
    raise RuntimeError(f"the API at {base} did not become healthy in {timeout:.0f} s")


# -- submit -------------------------------------------------------------------------------------
def scene_files(path: Path) -> tuple[str, list[tuple[str, bytes]]]:
    """(content type of the scene part, [(relative path, bytes)] of the files it references)."""
    suffix = path.suffix.lower()
    if suffix == ".zip":
        return "application/zip", []
    if suffix == ".nff":
        return "text/plain", []
    from tracer.loading import load_scene
    from tracer.scene import SceneError

    try:
        scene = load_scene(path)
    except SceneError as err:  # let the server report it the same way; send no assets
        del err
        return "application/json", []
    assets = []
    for obj in scene.objects:
        if obj.type == "mesh":
            assets.append((obj.path, (path.parent / obj.path).read_bytes()))
            for extra in _gltf_buffers(path.parent / obj.path):
                rel = str(Path(obj.path).parent / extra.name)
                assets.append((rel, extra.read_bytes()))
    kind = "application/x-yaml" if suffix in (".yaml", ".yml") else "application/json"
    return kind, assets


def _gltf_buffers(mesh: Path) -> list[Path]:
    if mesh.suffix.lower() != ".gltf":
        return []
    doc = json.loads(mesh.read_text())
    return [mesh.parent / b["uri"] for b in doc.get("buffers", []) if "uri" in b
            and not b["uri"].startswith("data:")]  # fmt: skip


def submit(
    scene: str,
    server: str,
    *,
    wait: bool = False,
    output: Path | None = None,
    tile_size: int | None = None,
    priority: int | None = None,
    name: str | None = None,
) -> int:
    """Upload a scene; optionally wait with a progress bar and download the image."""
    import httpx

    path = Path(scene)
    try:
        kind, assets = scene_files(path)
        body = path.read_bytes()
    except OSError as err:
        print(f"rayfarm: cannot read {scene}: {err}", file=sys.stderr)
        return 2
    fields = {k: str(v) for k, v in (("tile_size", tile_size), ("priority", priority),
                                     ("name", name or path.stem)) if v is not None}  # fmt: skip
    files = [("scene", (path.name, body, kind))]
    files += [("assets", (rel, data, "application/octet-stream")) for rel, data in assets]
    api = server.rstrip("/") + "/api/v1"
    try:
        r = httpx.post(f"{api}/jobs", data=fields, files=files, timeout=120)
    except httpx.HTTPError as err:
        print(f"rayfarm: cannot reach {server}: {err}", file=sys.stderr)
        return 2
    if r.status_code != 201:
        print(f"rayfarm: the server refused {scene} ({r.status_code}):", file=sys.stderr)
        print(_explain(r), file=sys.stderr)
        return 1
    job = r.json()
    print(f"job {job['id']} queued: {job['tiles_total']} tiles; {server.rstrip('/')}/",
          flush=True)  # fmt: skip
    if not (wait or output):
        return 0
    job = _wait(api, job)
    if job["status"] != "done":
        print(f"job {job['id']} {job['status']}: {job.get('error') or ''}", file=sys.stderr)
        return 1
    if output:
        fmt = "exr" if output.suffix.lower() == ".exr" else "png"
        img = httpx.get(f"{api}/jobs/{job['id']}/image", params={"format": fmt}, timeout=120)
        img.raise_for_status()
        output.parent.mkdir(parents=True, exist_ok=True)
        output.write_bytes(img.content)
        print(f"image written to {output}", flush=True)
    return 0


def _explain(r) -> str:
    try:
        body = r.json()
    except ValueError:
        return r.text
    lines = [str(body.get("detail", ""))]
    for e in body.get("errors", []) or []:
        lines.append(f"  {e.get('loc')}: {e.get('msg')}")
    return "\n".join(x for x in lines if x)


def _wait(api: str, job: dict) -> dict:
    import httpx
    from tqdm import tqdm

    with tqdm(total=job["tiles_total"], unit="tile", desc=job["id"], mininterval=0.5) as bar:
        while True:
            job = httpx.get(f"{api}/jobs/{job['id']}", timeout=30).json()
            bar.update(job["tiles_done"] - bar.n)
            if job["status"] in FINISHED:
                return job
            time.sleep(0.3)


def cmd_submit(args) -> int:
    out = Path(args.output) if args.output else None
    return submit(args.scene, args.server, wait=args.wait, output=out, tile_size=args.tile_size,
                  priority=args.priority, name=args.name)  # fmt: skip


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
            "bench": cmd_bench}  # fmt: skip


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
    return (local.get(args.command) or COMMANDS[args.command])(args)


if __name__ == "__main__":
    sys.exit(main())
