"""What one job may cost: checked when it is submitted, before anything is stored.

A job past a limit is a 422 whose body names the limit and its value (`limit`, `value`, and an
`errors` entry at the scene field at fault). The limits are server settings (service/settings.py);
`GET /api/v1/limits` shows them with the upload limits.
"""

from __future__ import annotations

from typing import Any

from tracer.scene import Scene

from .errors import error_at
from .settings import MAX_TILE, PRIORITY, Settings

JOB_LIMITS = (
    "max_pixels",
    "max_tiles",
    "max_spp",
    "max_depth",
    "max_samples",
    "max_live_jobs",
    "max_farm_jobs",
    "max_progressive_pixels",
    "max_photons",
)
UPLOAD_LIMITS = ("max_upload_bytes", "max_unpacked_bytes", "max_zip_entries")
TIMEOUTS = ("header_timeout_s", "body_timeout_s")


def _over(loc: str, limit: str, value: int, what: str) -> Exception:
    msg = f"{what} exceeds the server's limit {limit} = {value}"
    return error_at(422, loc, msg, f"the job is too costly: {loc}: {msg}", limit=limit, value=value)


def tile_count(width: int, height: int, tile_size: int) -> int:
    """The tiles of a width x height image at tile_size (tracer.tiles.tile_grid's count)."""
    return -(-width // tile_size) * -(-height // tile_size)


def check_cost(scene: Scene, tile_size: int, settings: Settings, progressive: bool = False) -> None:
    """Raise the 422 of the first limit the job passes (settings' max_*), else return."""
    image = scene.image
    if image.max_depth > settings.max_depth:
        raise _over("image.max_depth", "max_depth", settings.max_depth,
                    f"max_depth {image.max_depth}")  # fmt: skip
    if image.adaptive is not None:
        spp, spp_loc = image.adaptive.max_spp, "image.adaptive.max_spp"
    else:
        spp, spp_loc = image.spp, "image.spp"
    if spp > settings.max_spp:
        raise _over(spp_loc, "max_spp", settings.max_spp, f"{spp} samples per pixel")
    pixels = image.width * image.height
    size = f"width x height = {image.width} x {image.height} = {pixels}"
    if pixels > settings.max_pixels:
        raise _over("image.width", "max_pixels", settings.max_pixels, size)
    tiles = tile_count(image.width, image.height, tile_size)
    if tiles > settings.max_tiles:
        raise _over("tile_size", "max_tiles", settings.max_tiles,
                    f"{tiles} tiles of {tile_size} pixels ({size})")  # fmt: skip
    if scene.caustics is not None and scene.caustics.photons > settings.max_photons:
        raise _over("caustics.photons", "max_photons", settings.max_photons,
                    f"{scene.caustics.photons} photons")  # fmt: skip
    if progressive and pixels > settings.max_progressive_pixels:
        raise _over("progressive", "max_progressive_pixels", settings.max_progressive_pixels,
                    f"a progressive job of {size}")  # fmt: skip
    if pixels * spp > settings.max_samples:
        raise _over(spp_loc, "max_samples", settings.max_samples,
                    f"pixels x samples = {pixels} x {spp} = {pixels * spp}")  # fmt: skip


def check_live_jobs(mine: int, farm: int, settings: Settings) -> None:
    """The 422 when the submitter has `mine` live (queued or rendering) jobs already, its limit
    (max_live_jobs), or the farm has `farm` (max_farm_jobs, every user's)."""
    for live, limit, whose in ((mine, "max_live_jobs", "of yours"), (farm, "max_farm_jobs",
                                                                       "on the farm")):  # fmt: skip
        value = getattr(settings, limit)
        if live >= value:
            msg = (f"{live} live jobs (queued or rendering) {whose} already: a new one exceeds "
                   f"the server's limit {limit} = {value}")  # fmt: skip
            raise error_at(422, "jobs", msg, f"too many jobs: {msg}", limit=limit, value=value)


def limits_view(settings: Settings) -> dict[str, Any]:
    """GET /limits: every limit by its setting's name."""
    return {
        "jobs": {k: getattr(settings, k) for k in JOB_LIMITS},
        "uploads": {k: getattr(settings, k) for k in UPLOAD_LIMITS},
        "timeouts": {k: getattr(settings, k) for k in TIMEOUTS},
        "retention": {"job_ttl_s": settings.job_ttl_s},
        "fields": {"tile_size": [1, MAX_TILE], "priority": list(PRIORITY)},
    }
