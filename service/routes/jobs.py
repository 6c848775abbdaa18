"""/api/v1/jobs: submitting, listing, inspecting, cancelling and deleting jobs."""

from __future__ import annotations

import shutil
from collections.abc import AsyncIterator
from typing import Annotated

from fastapi import APIRouter, Query, Request, Response
from fastapi.concurrency import run_in_threadpool
from starlette.formparsers import MultiPartException, MultiPartParser
from starlette.requests import ClientDisconnect

from worker.queue import FINISHED, LIVE, Status

from ..auth import PrincipalDep, owned_job
from ..deps import ControlsDep, PreviewsDep, QueueDep, SettingsDep
from ..errors import ApiError
from ..imaging import job_dir
from ..settings import MAX_TILE, PRIORITY, Settings
from ..submit import submit_job
from ..uploads import (
    JSON_TYPES,
    MULTIPART,
    YAML_TYPES,
    ZIP_TYPES,
    ByteCounter,
    Limits,
    Part,
    check_content_length,
    media_type,
    parse_options,
    unsupported,
    upload_from_body,
    upload_from_parts,
)
from ..views import ErrorBody, Job, JobTiles, JobTilesDetail, job_view

LOW, HIGH = PRIORITY

router = APIRouter(tags=["jobs"])
MAX_FIELDS = 16  # plain (non-file) form fields: tile_size, priority, name, scene
MAX_OFFSET = 1 << 31  # ?offset= (Redis takes 64-bit ranges: a bigger one was a 500)
DRAIN_CAP = 64 << 20  # after an early 4xx, read (and drop) this much more so the client sees it
ERRORS = {
    code: {"model": ErrorBody, "description": text}
    for code, text in [
        (400, "malformed body, or a zip entry with a bad path"),
        (404, "no such job"),
        (409, "the job's state does not allow this"),
        (413, "the body, or the unpacked zip, is too large"),
        (415, "unsupported content type or scene format"),
        (408, "the body did not arrive in time (body_timeout_s between chunks)"),
        (
            422,
            "invalid scene or fields, or a job past a limit (GET /limits); `errors` lists "
            "each problem's location",
        ),
    ]
}
UPLOAD_BODY = {
    "requestBody": {
        "required": True,
        "content": {
            "application/json": {"schema": {"type": "object", "description": "scene-v1"}},
            "application/yaml": {"schema": {"type": "string", "description": "scene-v1"}},
            "application/zip": {"schema": {"type": "string", "format": "binary"}},
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "required": ["scene"],
                    "properties": {
                        "scene": {"type": "string", "format": "binary",
                                  "description": "a .json/.yaml scene document or a .zip"},
                        "assets": {"type": "array",
                                   "items": {"type": "string", "format": "binary"},
                                   "description": "referenced files; filename = relative path"},
                        "tile_size": {"type": "integer", "minimum": 1, "maximum": MAX_TILE},
                        "priority": {"type": "integer", "minimum": LOW, "maximum": HIGH},
                        "name": {"type": "string", "maxLength": 200},
                    },
                }
            },
        },
    }
}  # fmt: skip


def _limits(settings: Settings) -> Limits:
    return Limits(settings.max_upload_bytes, settings.max_unpacked_bytes, settings.max_zip_entries)


async def _counted(stream: AsyncIterator[bytes], counter: ByteCounter) -> AsyncIterator[bytes]:
    async for chunk in stream:
        counter.add(len(chunk))
        yield chunk


async def _drain(stream: AsyncIterator[bytes]) -> None:
    """Read what the client still sends (up to a cap) so that it gets to read our answer."""
    seen = 0
    try:
        async for chunk in stream:
            seen += len(chunk)
            if seen > DRAIN_CAP:
                break
    except (ClientDisconnect, RuntimeError):
        pass


async def _read_parts(request: Request, stream: AsyncIterator[bytes], limits: Limits) -> list[Part]:
    parser = MultiPartParser(
        request.headers,
        _counted(stream, ByteCounter(limits.max_upload_bytes)),
        max_files=limits.max_zip_entries + 1,
        max_fields=MAX_FIELDS,
        max_part_size=limits.max_upload_bytes,
    )
    try:
        form = await parser.parse()
    except MultiPartException as exc:
        raise ApiError(400, f"malformed multipart body: {exc.message}",
                       [{"loc": "body", "msg": exc.message}]) from None  # fmt: skip
    parts = []
    for name, value in form.multi_items():
        if isinstance(value, str):
            parts.append(Part(name, value.encode()))
        else:
            data = await value.read()
            parts.append(Part(name, data, value.filename, value.content_type))
            await value.close()
    return parts


@router.post(
    "/jobs",
    status_code=201,
    response_model=Job,
    responses={k: v for k, v in ERRORS.items() if k != 404 and k != 409},
    openapi_extra=UPLOAD_BODY,
    summary="Submit a scene as a new job",
)
async def create_job(
    request: Request,
    response: Response,
    queue: QueueDep,
    settings: SettingsDep,
    principal: PrincipalDep,
    tile_size: Annotated[int | None, Query(ge=1, le=MAX_TILE, description="tile edge")] = None,
    priority: Annotated[
        int | None, Query(ge=PRIORITY[0], le=PRIORITY[1], description="higher first")
    ] = None,
    name: Annotated[str | None, Query(max_length=200)] = None,
    progressive: Annotated[
        bool | None,
        Query(description="the whole image early, then sharper pass by pass (farm-api.md)"),
    ] = None,
) -> dict:
    """The body is a scene document (JSON/YAML), a zip, or multipart/form-data (part `scene`,
    parts `assets`). 201 with the job and a Location header; on any error nothing is queued."""
    limits = _limits(settings)
    ctype = request.headers.get("content-type")
    mtype = media_type(ctype)
    stream = request.stream()
    try:
        check_content_length(request.headers.get("content-length"), limits.max_upload_bytes)
        fields: dict[str, str] = {}
        if mtype == MULTIPART:
            parts = await _read_parts(request, stream, limits)
            upload, fields = await run_in_threadpool(upload_from_parts, parts, limits)
        elif mtype in JSON_TYPES + YAML_TYPES + ZIP_TYPES:
            body = bytearray()
            async for chunk in _counted(stream, ByteCounter(limits.max_upload_bytes)):
                body += chunk
            upload = await run_in_threadpool(upload_from_body, ctype, bytes(body), limits)
        else:
            raise unsupported(f"content type {mtype or '(none)'!r}")
    except ApiError:
        await _drain(stream)
        raise
    query = {"tile_size": tile_size, "priority": priority, "name": name,
             "progressive": progressive}  # fmt: skip
    options = parse_options(query | {k: v for k, v in fields.items() if v.strip()},
                            settings.default_tile)  # fmt: skip
    job = await run_in_threadpool(submit_job, queue, upload, options, settings, principal.name)
    rec = await run_in_threadpool(queue.job, job)
    response.headers["Location"] = f"/api/v1/jobs/{job}"
    return job_view(rec)


@router.get("/jobs", response_model=list[Job], summary="The jobs, newest first")
def list_jobs(
    queue: QueueDep,
    controls: ControlsDep,
    principal: PrincipalDep,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Annotated[int, Query(ge=0, le=MAX_OFFSET)] = 0,
) -> list[dict]:
    """A user's own jobs; every job for an admin."""
    owner = None if principal.admin else principal.name
    waiting = controls.waiting()
    out = []
    for job in queue.job_ids(offset=offset, limit=limit, owner=owner):
        rec = queue.job(job)
        if rec is not None:  # deleted between the two reads
            out.append(job_view(rec, behind=_shown(queue, waiting.get(job), principal)))
    return out


def _shown(queue, blocker: str | None, principal) -> str | None:
    """The blocking job's id, if the principal may see it; else just that there is one."""
    if blocker is None or principal.admin or queue.job_owner(blocker) == principal.name:
        return blocker
    return "another job"


@router.get("/jobs/{job_id}", response_model=Job, responses={404: ERRORS[404]})
def get_job(job_id: str, queue: QueueDep, controls: ControlsDep, principal: PrincipalDep) -> dict:
    rec = owned_job(queue, job_id, principal)
    return job_view(rec, behind=_shown(queue, controls.waiting().get(job_id), principal))


@router.get(
    "/jobs/{job_id}/tiles",
    response_model=JobTiles | JobTilesDetail,
    responses={404: ERRORS[404]},
    summary="Which tiles are done; with ?detail=true each tile's state, worker, attempts, "
    "render seconds and last error (the task view)",
)
def get_job_tiles(
    job_id: str,
    queue: QueueDep,
    controls: ControlsDep,
    principal: PrincipalDep,
    detail: Annotated[bool, Query(description="every tile's task record too")] = False,
) -> JobTiles | JobTilesDetail:
    """The events stream keeps the last ~10,000 events, so a viewer of a bigger job cannot
    rebuild its grid from the replay: it reads this, then follows the events from replay_from
    (read first, so no tile committed in between is missed; a tile seen twice is harmless)."""
    rec = owned_job(queue, job_id, principal)
    last = queue.last_event_id(job_id)
    ms = int(last.split("-")[0])
    done = sorted(queue.committed_tiles(job_id))
    replay = f"{max(0, ms - 10_000)}-0" if ms else "0-0"
    if detail:
        return JobTilesDetail(tiles_total=rec["tiles_total"], done=done, replay_from=replay,
                              tiles=controls.tile_detail(rec),
                              blocked_workers=queue.blocked_workers(job_id))  # fmt: skip
    return JobTiles(tiles_total=rec["tiles_total"], done=done, replay_from=replay)


@router.post(
    "/jobs/{job_id}/cancel",
    response_model=Job,
    responses={404: ERRORS[404], 409: ERRORS[409]},
    summary="Stop a job: queued tiles are dropped, running ones discarded",
)
def cancel_job(job_id: str, queue: QueueDep, principal: PrincipalDep) -> dict:
    rec = owned_job(queue, job_id, principal)
    if rec["status"] in FINISHED:
        raise _finished(job_id, rec["status"])
    status = queue.cancel(job_id)
    if status != Status.CANCELLED:  # it finished meanwhile
        raise _finished(job_id, status)
    return job_view(owned_job(queue, job_id, principal))


def _finished(job_id: str, status: str) -> ApiError:
    return ApiError(409, f"job {job_id} is already {status}",
                    [{"loc": "status", "msg": f"job is {status}"}], status=status)  # fmt: skip


@router.delete(
    "/jobs/{job_id}",
    status_code=204,
    response_class=Response,
    responses={404: ERRORS[404], 409: ERRORS[409]},
    summary="Remove a finished or cancelled job and its data",
)
def delete_job(
    job_id: str,
    queue: QueueDep,
    settings: SettingsDep,
    previews: PreviewsDep,
    principal: PrincipalDep,
) -> Response:
    rec = owned_job(queue, job_id, principal)
    if rec["status"] in LIVE or not queue.delete(job_id):
        rec = owned_job(queue, job_id, principal)
        msg = f"job {job_id} is {rec['status']}: cancel it first"
        raise ApiError(409, msg, [{"loc": "status", "msg": msg}], status=rec["status"])
    shutil.rmtree(job_dir(settings.data_dir, job_id), ignore_errors=True)
    previews.drop(job_id)
    return Response(status_code=204)
