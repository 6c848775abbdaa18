"""Operating jobs (farm-api.md "Operating jobs"): pause, resume, PATCH priority and name, retry a
failed job, drain a worker. The state changes are worker/controls.py's (atomic Lua scripts)."""

from __future__ import annotations

from fastapi import APIRouter

from worker.keys import valid_worker_id

from ..auth import AdminDep, PrincipalDep, owned_job
from ..deps import ControlsDep, QueueDep
from ..errors import ApiError, error_at, not_found
from ..views import ErrorBody, Job, JobPatch, Worker, job_view, worker_view

router = APIRouter(tags=["operating jobs"])
ERRORS = {
    404: {"model": ErrorBody, "description": "no such job (or another user's)"},
    409: {"model": ErrorBody, "description": "the job's status does not allow it"},
}


def _conflict(job_id: str, status: str, wanted: str) -> ApiError:
    msg = f"job {job_id} is {status}: {wanted}"
    return ApiError(409, msg, [{"loc": "status", "msg": msg}], status=status)


@router.post(
    "/jobs/{job_id}/pause",
    response_model=Job,
    responses=ERRORS,
    summary="Workers take no new tile of the job; tiles being rendered finish and count",
)
def pause_job(job_id: str, queue: QueueDep, controls: ControlsDep, principal: PrincipalDep) -> dict:
    rec = owned_job(queue, job_id, principal)
    status = controls.pause(job_id) if rec["status"] in ("queued", "rendering") else rec["status"]
    if status != "paused" or rec["status"] == "paused":
        raise _conflict(job_id, status, "only a queued or rendering job can be paused")
    return job_view(owned_job(queue, job_id, principal))


@router.post(
    "/jobs/{job_id}/resume",
    response_model=Job,
    responses=ERRORS,
    summary="A paused job goes back to queued or rendering",
)
def resume_job(
    job_id: str, queue: QueueDep, controls: ControlsDep, principal: PrincipalDep
) -> dict:
    rec = owned_job(queue, job_id, principal)
    if rec["status"] != "paused":
        raise _conflict(job_id, rec["status"], "only a paused job can be resumed")
    status = controls.resume(job_id)
    if status not in ("queued", "rendering", "done"):
        raise _conflict(job_id, status, "only a paused job can be resumed")
    return job_view(owned_job(queue, job_id, principal))


@router.patch(
    "/jobs/{job_id}",
    response_model=Job,
    responses={
        400: {"model": ErrorBody, "description": "a body that is not JSON"},
        404: ERRORS[404],
        422: {"model": ErrorBody, "description": "bad fields"},
    },
    summary="A new priority (for the next tile any worker takes) and/or name",
)
def patch_job(
    job_id: str, body: JobPatch, queue: QueueDep, controls: ControlsDep, principal: PrincipalDep
) -> dict:
    owned_job(queue, job_id, principal)
    if body.priority is None and body.name is None:
        raise error_at(422, "body", 'nothing to change: give "priority" and/or "name"')
    name = body.name.strip() if body.name is not None else None
    if not controls.patch(job_id, body.priority, name):
        raise not_found("job", job_id)
    return job_view(owned_job(queue, job_id, principal))


@router.post(
    "/jobs/{job_id}/retry",
    response_model=Job,
    responses=ERRORS,
    summary="A failed job's tiles that are not committed go back to its queue, with "
    "fresh attempt counts; its committed tiles stay",
)
def retry_job(job_id: str, queue: QueueDep, controls: ControlsDep, principal: PrincipalDep) -> dict:
    rec = owned_job(queue, job_id, principal)
    if rec["status"] != "failed":
        raise _conflict(job_id, rec["status"], "only a failed job can be retried")
    status = controls.retry(job_id)
    if status not in ("queued", "rendering"):
        raise _conflict(job_id, status, "only a failed job can be retried")
    return job_view(owned_job(queue, job_id, principal))


@router.post(
    "/jobs/{job_id}/finish",
    response_model=Job,
    responses=ERRORS,
    summary="A progressive job ends after its current pass, done, with the image of the passes "
    "finished",
)
def finish_job(job_id: str, queue: QueueDep, principal: PrincipalDep) -> dict:
    rec = owned_job(queue, job_id, principal)
    if not rec["progressive"]:
        raise _conflict(job_id, rec["status"], "only a progressive job can be finished early "
                        "(submit it with progressive=true)")  # fmt: skip
    if rec["status"] not in ("queued", "rendering", "paused"):
        raise _conflict(job_id, rec["status"], "only a live job can be finished")
    queue.request_finish(job_id)
    return job_view(owned_job(queue, job_id, principal))


@router.post(
    "/workers/{worker_id}/drain",
    response_model=Worker,
    responses={
        404: {"model": ErrorBody, "description": "no such worker"},
        409: {"model": ErrorBody, "description": "the worker is not running"},
    },
    summary="The worker finishes its current tile, takes no more, and exits (admin)",
)
def drain_worker(worker_id: str, queue: QueueDep, controls: ControlsDep, _admin: AdminDep) -> dict:
    if not valid_worker_id(worker_id):
        raise not_found("worker", worker_id)
    state = controls.drain(worker_id)
    if state is None:
        raise not_found("worker", worker_id)
    if state == "gone":
        msg = f"worker {worker_id} is not running (no heartbeat)"
        raise ApiError(409, msg, [{"loc": "path.worker_id", "msg": msg}])
    info = next((w for w in queue.workers() if w["id"] == worker_id), {"id": worker_id})
    return worker_view(info)
