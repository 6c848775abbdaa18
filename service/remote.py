"""The farm's client commands over HTTP: `rayfarm submit` and `rayfarm token` (the API is the
only way in; they never touch Redis).

The token they send is the first of: `--token`, `RAYFARM_TOKEN`, and the `admin.token` that
`rayfarm up` keeps in its data folder (DEFAULT_TOKEN_FILE, or `RAYFARM_TOKEN_FILE`), so that on
the machine that runs `rayfarm up` they work with no setup.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import httpx

from worker.queue import FINISHED

DEFAULT_SERVER = "http://127.0.0.1:8000"
DEFAULT_TOKEN_FILE = Path("rayfarm-data") / "admin.token"
TOKEN_FILE_NAME = "admin.token"
IMAGE_FORMATS = {".png": "png", ".exr": "exr"}  # -o's suffix: the image route's ?format=


def add_client_options(parser) -> None:
    """--server and --token, with their environment defaults."""
    parser.add_argument("--server", default=os.environ.get("RAYFARM_SERVER", DEFAULT_SERVER),
                        help="the farm's API (RAYFARM_SERVER; default %(default)s)")  # fmt: skip
    parser.add_argument("--token", default=None, help="an API token (RAYFARM_TOKEN; default: "
                        "rayfarm up's ./rayfarm-data/admin.token)")  # fmt: skip


def resolve_token(given: str | None) -> str | None:
    """--token, else RAYFARM_TOKEN, else the token file's first line; None if there is none."""
    if given:
        return given.strip()
    if os.environ.get("RAYFARM_TOKEN"):
        return os.environ["RAYFARM_TOKEN"].strip()
    path = Path(os.environ.get("RAYFARM_TOKEN_FILE") or DEFAULT_TOKEN_FILE)
    try:
        return path.read_text(encoding="utf-8").strip() or None
    except OSError:
        return None


def write_token_file(path: Path, token: str) -> None:
    """The token in a file only its owner can read (mode 0600 from the start, never wider)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.unlink(missing_ok=True)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(token + "\n")
    os.replace(tmp, path)


class Remote:
    """An HTTP client of one farm's /api/v1, with its token."""

    def __init__(self, server: str, token: str | None) -> None:
        self.server = server.rstrip("/")
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self.http = httpx.Client(base_url=self.server + "/api/v1", headers=headers, timeout=120)

    def __enter__(self) -> Remote:
        return self

    def __exit__(self, *exc) -> None:
        self.http.close()


def explain(r: httpx.Response) -> str:
    """An error answer's detail and its located problems, one a line."""
    try:
        body = r.json()
    except ValueError:
        return r.text
    lines = [str(body.get("detail", ""))]
    for e in body.get("errors", []) or []:
        lines.append(f"  {e.get('loc')}: {e.get('msg')}")
    if r.status_code == 401:
        lines.append("  (give a token: --token, RAYFARM_TOKEN, or run where rayfarm up keeps "
                     f"{DEFAULT_TOKEN_FILE})")  # fmt: skip
    return "\n".join(x for x in lines if x)


def refused(what: str, r: httpx.Response) -> int:
    print(f"rayfarm: {what}: the server answered {r.status_code}:", file=sys.stderr)
    print(explain(r), file=sys.stderr)
    return 1


def unreachable(server: str, err: Exception) -> int:
    print(f"rayfarm: cannot reach {server}: {err}", file=sys.stderr)
    return 2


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
    token: str | None = None,
    wait: bool = False,
    output: Path | None = None,
    tile_size: int | None = None,
    priority: int | None = None,
    name: str | None = None,
    progressive: bool = False,
) -> int:
    """Upload a scene; optionally wait with a progress bar and download the image."""
    path = Path(scene)
    if output is not None and output.suffix.lower() not in IMAGE_FORMATS:
        print(f"rayfarm: the image must end in .png or .exr, not {output.name!r} (nothing was "
              "uploaded)", file=sys.stderr)  # fmt: skip
        return 2
    try:
        kind, assets = scene_files(path)
        body = path.read_bytes()
    except OSError as err:
        print(f"rayfarm: cannot read {scene}: {err}", file=sys.stderr)
        return 2
    fields = {k: str(v) for k, v in (("tile_size", tile_size), ("priority", priority),
                                     ("name", name or path.stem)) if v is not None}  # fmt: skip
    if progressive:
        fields["progressive"] = "true"
    files = [("scene", (path.name, body, kind))]
    files += [("assets", (rel, data, "application/octet-stream")) for rel, data in assets]
    with Remote(server, resolve_token(token)) as farm:
        try:
            r = farm.http.post("/jobs", data=fields, files=files)
            if r.status_code != 201:
                return refused(f"submitting {scene}", r)
            job = r.json()
            passes = f", {job['passes']} passes" if job.get("progressive") else ""
            print(f"job {job['id']} queued: {job['tiles_total']} tiles{passes}; {farm.server}/",
                  flush=True)  # fmt: skip
            if not (wait or output):
                return 0
            try:
                job = _wait(farm, job)
            except KeyboardInterrupt:
                print(interrupted_message(job["id"], farm.server), file=sys.stderr, flush=True)
                return 130
            if job is None or job["status"] != "done":
                status = "gone" if job is None else f"{job['status']}: {job.get('error') or ''}"
                print(f"job {job['id'] if job else ''} {status}", file=sys.stderr)
                return 1
            if output:
                fmt = IMAGE_FORMATS[output.suffix.lower()]
                img = farm.http.get(f"/jobs/{job['id']}/image", params={"format": fmt})
                if img.status_code != 200:
                    return refused(f"downloading job {job['id']}'s image", img)
                output.parent.mkdir(parents=True, exist_ok=True)
                output.write_bytes(img.content)
                print(f"image written to {output}", flush=True)
        except httpx.HTTPError as err:
            return unreachable(server, err)
    return 0


def interrupted_message(job: str, server: str) -> str:
    """What Ctrl-C of `submit --wait` leaves: the job renders on, and how to cancel it."""
    return (f"rayfarm submit: stopped waiting; job {job} keeps rendering on the farm "
            f"({server}/). Cancel it with: rayfarm jobs cancel {job}  (or POST "
            f"{server}/api/v1/jobs/{job}/cancel)")  # fmt: skip


def _wait(farm: Remote, job: dict) -> dict | None:
    """The job once finished, following it with a progress bar; None if it went away. Says
    so, once, while the job waits in the queue for a worker. The bar shows the API's progress
    and eta_s (one ETA, the job view's and the list's), and a progressive job's pass."""
    from tqdm import tqdm

    said_queued = False
    fmt = "{desc}: {percentage:3.0f}%|{bar}|"
    with tqdm(total=1000, desc=job["id"], mininterval=0.5, bar_format=fmt) as bar:
        while True:
            r = farm.http.get(f"/jobs/{job['id']}", timeout=30)
            if r.status_code != 200:
                print(explain(r), file=sys.stderr)
                return None
            job = r.json()
            if job["status"] == "queued" and not said_queued:
                bar.write(f"job {job['id']} is queued, waiting for a worker (no tile rendered "
                          "yet)", file=sys.stderr)  # fmt: skip
                said_queued = True
            bar.update(int(job["progress"] * 1000) - bar.n)
            bar.set_description_str(f"{job['id']} ({progress_note(job)})", refresh=False)
            if job["status"] in FINISHED:
                return job
            time.sleep(0.3)


def progress_note(job: dict) -> str:
    """`tiles 12/80, pass 2/5, 41 s left` (the API's numbers; `rayfarm jobs` shows the same)."""
    parts = [f"tiles {job['tiles_done']}/{job['tiles_total']}"]
    if job.get("progressive"):
        parts.append(f"pass {min(job['pass'] + 1, job['passes'])}/{job['passes']}"
                     + (", finishing" if job.get("finishing") else ""))  # fmt: skip
    eta = job.get("eta_s")
    parts.append(f"{eta:.0f} s left" if eta is not None else "time left unknown")
    return ", ".join(parts)


def cmd_submit(args) -> int:
    out = Path(args.output) if args.output else None
    return submit(args.scene, args.server, token=args.token, wait=args.wait, output=out,
                  tile_size=args.tile_size, priority=args.priority, name=args.name,
                  progressive=args.progressive)  # fmt: skip


# -- rayfarm token --------------------------------------------------------------------------------
def add_token_command(sub) -> None:
    t = sub.add_parser("token", help="API tokens: create, list, revoke (an admin's token)")
    verbs = t.add_subparsers(dest="verb", required=True)
    create = verbs.add_parser("create", help="a new token, printed once")
    create.add_argument("name", help="who it is for (letters, digits, . _ -): its jobs' owner")
    create.add_argument("--admin", action="store_true", help="an admin token (default: user)")
    verbs.add_parser("list", help="the tokens' names, roles, created and last used")
    revoke = verbs.add_parser("revoke", help="revoke a token at once")
    revoke.add_argument("name")
    for p in (create, *verbs.choices.values()):
        if not any(a.dest == "server" for a in p._actions):
            add_client_options(p)


def cmd_token(args) -> int:
    with Remote(args.server, resolve_token(args.token)) as farm:
        try:
            if args.verb == "create":
                role = "admin" if args.admin else "user"
                r = farm.http.post("/tokens", json={"name": args.name, "role": role})
                if r.status_code != 201:
                    return refused(f"creating token {args.name!r}", r)
                print(r.json()["token"])
                print(f"(a {role} token named {args.name!r}: shown this once, keep it safe)",
                      file=sys.stderr)  # fmt: skip
            elif args.verb == "list":
                r = farm.http.get("/tokens")
                if r.status_code != 200:
                    return refused("listing tokens", r)
                print(f"{'NAME':<24} {'ROLE':<6} {'CREATED':<25} LAST USED")
                for t in r.json():
                    print(f"{t['name']:<24} {t['role']:<6} {t['created_at'] or '-':<25} "
                          f"{t['last_used'] or '-'}")  # fmt: skip
            else:
                r = farm.http.delete(f"/tokens/{args.name}")
                if r.status_code != 204:
                    return refused(f"revoking token {args.name!r}", r)
                print(f"token {args.name!r} revoked", file=sys.stderr)
        except httpx.HTTPError as err:
            return unreachable(args.server, err)
    return 0
