"""/api/v1/limits: what one job may cost and how big an upload may be (the server's settings)."""

from __future__ import annotations

from fastapi import APIRouter

from ..deps import SettingsDep
from ..limits import limits_view
from ..views import Limits

router = APIRouter(tags=["limits"])


@router.get("/limits", response_model=Limits, summary="The server's limits on jobs and uploads")
def get_limits(settings: SettingsDep) -> dict:
    """A job past one of `jobs` is refused at submission with a 422 naming the limit (`limit`)
    and its value (`value`); a body past `uploads` is a 413."""
    return limits_view(settings)
