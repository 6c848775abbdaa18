"""Validating an uploaded scene completely, then queueing it: nothing is queued on any error.

Validation writes the uploaded files to a temporary folder, loads the document against it
(`load_scene`), checks that every file a mesh reads was uploaded, and reads and checks each mesh
file (`check_meshes`: triangles there, coordinates finite, indices in range) without building a
`World` or its BVH: that is the workers' job, done once per scene per worker (a scene that
still fails to build there fails its job with the error). Only then is the scene stored under its
content hash and the job created (one MULTI/EXEC in `Queue.create_job`).
"""

from __future__ import annotations

import logging
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from tracer.identity import canonical_json, mesh_files, scene_hash
from tracer.loaders.meshes import check_meshes
from tracer.loading import load_scene
from tracer.passes import pass_count
from tracer.scene import Scene, SceneError
from worker import scene_cache
from worker.queue import Queue

from .errors import ApiError, error_at
from .limits import check_cost, check_live_jobs, tile_count
from .settings import Settings
from .uploads import JobOptions, Upload

log = logging.getLogger("rayfarm.service")


@dataclass(frozen=True)
class CheckedScene:
    """A scene proven traceable: its content hash, canonical document and the files it reads."""

    scene: Scene
    hash: str
    doc_json: str
    assets: dict[str, bytes]


def _invalid(doc_name: str, errors: list[dict]) -> ApiError:
    shown = "; ".join(f"{e['loc']}: {e['msg']}" if e["loc"] else e["msg"] for e in errors[:3])
    more = f" (and {len(errors) - 3} more)" if len(errors) > 3 else ""
    return ApiError(422, f"invalid scene {doc_name!r}: {shown}{more}", errors)


def write_assets(folder: Path, assets: dict[str, bytes]) -> None:
    """Write the (already path-checked) files under folder, as workers will; a file that cannot
    be stored is a 422 naming it."""
    for rel, data in assets.items():
        try:
            scene_cache.write_assets(folder, {rel: data})
        except OSError as exc:  # e.g. 'a' uploaded as a file and as a folder ('a/b')
            msg = f"cannot store this file: {exc.strerror or exc}"
            raise error_at(422, f"assets:{rel}", msg) from None


def _load(upload: Upload, workdir: Path, base: Path) -> Scene:
    """load_scene of the document, strictly as JSON or YAML when its kind is known (written to
    a file whose suffix says so), else by content; locations name the upload, not the file."""
    if upload.kind is None:
        return load_scene(upload.doc, base_dir=base)
    path = workdir / f"scene.{upload.kind}"
    path.write_bytes(upload.doc)
    try:
        return load_scene(path, base_dir=base)
    except SceneError as exc:
        for e in exc.errors:
            e["loc"] = e["loc"].replace(str(path), upload.doc_name)
        raise


def _scrub(exc: ApiError, workdir: Path) -> ApiError:
    """The error without the server's temp folder in its messages: a file under the upload is
    named by its relative path ('mesh file meshes/a.obj ...')."""
    base = workdir.resolve() / "files"
    folders = [(f"{base}/", ""), (str(base), "."), (str(workdir.resolve()), "upload"),
               (str(workdir), "upload")]  # fmt: skip

    def clean(text: str) -> str:
        for folder, shown in folders:
            text = text.replace(folder, shown)
        return text

    exc.detail = clean(exc.detail)
    exc.errors = [{**e, "msg": clean(str(e.get("msg", "")))} for e in exc.errors]
    return exc


def check_scene(
    upload: Upload, workdir: Path, cost: Callable[[Scene], None] | None = None
) -> CheckedScene:
    """Validate the upload fully (see the module docstring) using the empty folder workdir;
    `cost` (which raises ApiError) sees the scene first, before any mesh is read. No error
    message shows workdir."""
    try:
        return _check_scene(upload, workdir, cost)
    except ApiError as exc:
        raise _scrub(exc, workdir) from None


def _check_scene(
    upload: Upload, workdir: Path, cost: Callable[[Scene], None] | None
) -> CheckedScene:
    base = workdir.resolve() / "files"
    base.mkdir()
    write_assets(base, upload.assets)
    try:
        scene = _load(upload, workdir, base)
    except SceneError as exc:
        raise _invalid(upload.doc_name, exc.errors) from None
    if cost is not None:
        cost(scene)
    try:
        files = mesh_files(scene)
    except SceneError as exc:
        raise _invalid(upload.doc_name, exc.errors) from None
    missing, used = [], {}
    for loc, path in files:
        if not path.is_relative_to(base):  # e.g. a .gltf buffer uri with '..'
            missing.append({"loc": loc, "msg": f"reads {path.name!r} from outside the upload"})
            continue
        rel = path.relative_to(base).as_posix()
        if path.is_file():
            used[rel] = path.read_bytes()
        else:
            uploaded = ", ".join(sorted(upload.assets)[:10]) or "none"
            msg = f"mesh file {rel!r} is referenced but was not uploaded (uploaded: {uploaded})"
            missing.append({"loc": loc, "msg": msg})
    if missing:
        raise _invalid(upload.doc_name, missing)
    try:
        check_meshes(scene)  # every mesh file read and checked; the workers build the World
        digest = scene_hash(scene)
    except SceneError as exc:
        raise _invalid(upload.doc_name, exc.errors) from None
    except Exception as exc:  # a mesh library's own error: still the upload's fault
        log.info("scene %r does not build", upload.doc_name, exc_info=True)
        errors = [{"loc": "", "msg": f"cannot build the scene: {exc}"}]
        raise _invalid(upload.doc_name, errors) from None
    return CheckedScene(scene, digest, canonical_json(scene).decode(), used)


def submit_job(
    queue: Queue, upload: Upload, options: JobOptions, settings: Settings, owner: str = ""
) -> str:
    """Validate (the scene, and its cost against the settings' limits), store the scene, create
    the job; returns the job id. Nothing is stored on any error. Blocking: run in a thread."""
    check_live_jobs(queue.live_jobs_of(owner), queue.live_job_count(), settings)
    with tempfile.TemporaryDirectory(prefix="rayfarm-upload-") as tmp:
        checked = check_scene(
            upload,
            Path(tmp),
            lambda scene: check_cost(scene, options.tile_size, settings, options.progressive),
        )
    image = checked.scene.image
    name = options.name or (PurePosixPath(upload.doc_name).stem if upload.doc_name != "document"
                            else "")  # fmt: skip
    queue.put_scene(checked.hash, checked.doc_json, checked.assets)
    return queue.create_job(
        checked.hash,
        image.width,
        image.height,
        options.tile_size,
        name=name,
        priority=options.priority,
        spp=image.spp,
        max_depth=image.max_depth,
        owner=owner,
        passes=pass_count(image) if options.progressive else 0,
        probe=tile_count(image.width, image.height, options.tile_size) >= settings.probe_tiles,
        adaptive=image.adaptive is not None,
        max_spp=image.adaptive.max_spp if image.adaptive is not None else image.spp,
        prepass=checked.scene.radiosity is not None or checked.scene.caustics is not None,
    )
