"""/api/v1/jobs/{id}/image and preview.png: the assembled image, and the image so far."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response
from fastapi.responses import FileResponse

from worker.queue import Status

from ..auth import PrincipalDep, owned_job
from ..deps import PreviewsDep, QueueDep, SettingsDep
from ..errors import ApiError
from ..imaging import FORMATS, image_path, preview_scale
from ..previews import build_samples_map
from ..views import ErrorBody

router = APIRouter(tags=["images"])
IMAGE = {"image/png": {}, "image/x-exr": {}}


@router.get(
    "/jobs/{job_id}/image",
    response_class=FileResponse,
    responses={
        200: {"content": IMAGE, "description": "the assembled image"},
        400: {"model": ErrorBody, "description": "unknown format"},
        404: {"model": ErrorBody, "description": "no such job"},
        409: {"model": ErrorBody, "description": "the job is not done"},
    },
    summary="The assembled image (PNG: 8-bit sRGB; EXR: linear float32)",
)
def get_image(
    job_id: str,
    queue: QueueDep,
    settings: SettingsDep,
    principal: PrincipalDep,
    fmt: Annotated[str, Query(alias="format", description="png or exr")] = "png",
) -> FileResponse:
    rec = owned_job(queue, job_id, principal)
    asked, fmt = fmt, fmt.lower()
    if fmt not in FORMATS:
        msg = f"unknown format {asked!r} (use png or exr)"
        raise ApiError(400, msg, [{"loc": "query.format", "msg": msg}])
    if rec["status"] != Status.DONE:
        progress = rec["tiles_done"] / rec["tiles_total"] if rec["tiles_total"] else 0.0
        msg = f"job {job_id} is {rec['status']} ({progress:.0%} of its tiles rendered)"
        raise ApiError(409, f"{msg}: the image is there once the job is done",
                       [{"loc": "status", "msg": msg}], status=rec["status"],
                       progress=progress)  # fmt: skip
    path = image_path(settings.data_dir, job_id, fmt)
    if not path.is_file():
        raise ApiError(404, f"the image file of job {job_id} is missing from the data folder")
    return FileResponse(path, media_type=FORMATS[fmt], filename=f"{rec['name'] or job_id}.{fmt}",
                        content_disposition_type="inline")  # fmt: skip


@router.get(
    "/jobs/{job_id}/preview.png",
    response_class=Response,
    responses={
        200: {"content": {"image/png": {}}, "description": "the tiles rendered so far"},
        404: {"model": ErrorBody, "description": "no such job"},
    },
    summary="The image as far as it is rendered (unrendered tiles are a checkerboard), at most "
    "1024 pixels on its long side",
)
def get_preview(
    job_id: str,
    queue: QueueDep,
    settings: SettingsDep,
    previews: PreviewsDep,
    principal: PrincipalDep,
) -> Response:
    rec = owned_job(queue, job_id, principal)
    headers = {"Cache-Control": "no-store"}
    final = image_path(settings.data_dir, job_id, "png")
    small = preview_scale(rec["width"], rec["height"]) == 1
    if rec["status"] == Status.DONE and small and final.is_file():
        return FileResponse(final, media_type="image/png", headers=headers)
    png = previews.get_or_build(queue, rec)
    return Response(png, media_type="image/png", headers=headers)


@router.get(
    "/jobs/{job_id}/samples.png",
    response_class=Response,
    responses={
        200: {"content": {"image/png": {}}, "description": "where the samples went"},
        404: {"model": ErrorBody, "description": "no such job"},
        409: {"model": ErrorBody, "description": "the job is not progressive"},
    },
    summary="A progressive job's convergence map: each pixel's samples so far (white: the most "
    "a pixel may take), at the preview's size",
)
def get_samples_map(job_id: str, queue: QueueDep, principal: PrincipalDep) -> Response:
    rec = owned_job(queue, job_id, principal)
    if not rec["progressive"]:
        msg = f"job {job_id} is not progressive: only progressive jobs keep samples per pixel"
        raise ApiError(409, msg, [{"loc": "path.job_id", "msg": msg}])
    png = build_samples_map(queue, rec)
    return Response(png, media_type="image/png", headers={"Cache-Control": "no-store"})
