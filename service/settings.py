"""The service's settings, read from environment variables (nothing is read at import time)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from functools import lru_cache
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, SecretStr

MiB = 1024 * 1024
MAX_TILE = 1024  # the largest tile edge a job may ask for
PRIORITY = (-1000, 1000)  # a job's priority range (higher first)

# environment variable → Settings field
ENV = {
    "REDIS_URL": "redis_url",
    "RAYFARM_DATA": "data_dir",
    "RAYFARM_MAX_UPLOAD_BYTES": "max_upload_bytes",
    "RAYFARM_MAX_UNPACKED_BYTES": "max_unpacked_bytes",
    "RAYFARM_MAX_ZIP_ENTRIES": "max_zip_entries",
    "RAYFARM_DEFAULT_TILE": "default_tile",
    "RAYFARM_ASSEMBLER": "assembler",
    "RAYFARM_PROBE_TILES": "probe_tiles",
    # retention
    "RAYFARM_JOB_TTL_S": "job_ttl_s",
    # what one job may cost (service/limits.py), and how long a slow client may take
    "RAYFARM_MAX_PIXELS": "max_pixels",
    "RAYFARM_MAX_TILES": "max_tiles",
    "RAYFARM_MAX_SPP": "max_spp",
    "RAYFARM_MAX_DEPTH": "max_depth",
    "RAYFARM_MAX_SAMPLES": "max_samples",
    "RAYFARM_MAX_LIVE_JOBS": "max_live_jobs",
    "RAYFARM_MAX_FARM_JOBS": "max_farm_jobs",
    "RAYFARM_MAX_PROGRESSIVE_PIXELS": "max_progressive_pixels",
    "RAYFARM_MAX_PHOTONS": "max_photons",
    "RAYFARM_HEADER_TIMEOUT_S": "header_timeout_s",
    "RAYFARM_BODY_TIMEOUT_S": "body_timeout_s",
    # authentication (service/auth.py, service/tokens.py)
    "RAYFARM_ADMIN_TOKEN": "admin_token",
    "RAYFARM_SESSION_TTL_S": "session_ttl_s",
    "RAYFARM_TRUSTED_ORIGINS": "trusted_origins",
}
LISTS = ("trusted_origins",)  # comma-separated in the environment


class Settings(BaseModel):
    """What the API process needs to know. Build one with `Settings.from_env()` or directly."""

    model_config = ConfigDict(frozen=True)

    redis_url: str = "redis://127.0.0.1:6379/0"
    data_dir: Path = Path("rayfarm-data")  # assembled images: data_dir/jobs/{id}/image.{exr,png}
    max_upload_bytes: int = Field(64 * MiB, ge=1)  # a request body larger than this is a 413
    max_unpacked_bytes: int = Field(256 * MiB, ge=1)  # total bytes unpacked from one zip
    max_zip_entries: int = Field(1000, ge=1)
    default_tile: int = Field(64, ge=1, le=MAX_TILE)
    assembler: bool = True  # run the assembler thread in this process
    # a job of at least this many tiles (not progressive: its first pass measures) starts with
    # a cost probe, and its tiles go out most expensive first (worker/schedule.py); a smaller
    # one's go in row order (the probe's round trip and ~0.6 ms a tile would outweigh it)
    probe_tiles: int = Field(64, ge=2)
    assemble_interval_s: float = Field(0.25, gt=0)  # assembler's longest wait (wake-ups end it)
    reconcile_interval_s: float = Field(2.0, gt=0)  # how often it re-queues lost tiles
    # the farm's throughput history (worker/history.py): a sample every this many seconds
    history_period_s: float = Field(5.0, gt=0, le=60)
    keepalive_s: float = Field(15.0, gt=0)  # SSE comment line period
    # retention: finished jobs (done, failed, cancelled) older than this are deleted with their
    # pixels, files and (once unused) scene by the assembler's sweep; 0 keeps them for ever
    job_ttl_s: float = Field(7 * 24 * 3600.0, ge=0)
    # -- limits: checked at submission, before anything is stored (defaults far above what a
    # one-machine farm meets in normal use; GET /api/v1/limits shows them)
    max_pixels: int = Field(8192 * 8192, ge=1)  # width x height
    max_tiles: int = Field(65_536, ge=1)  # tiles of one job at its tile size
    max_spp: int = Field(4096, ge=1)  # image.spp, and image.adaptive.max_spp
    max_depth: int = Field(64, ge=0)  # image.max_depth (the scene model itself has no bound)
    max_samples: int = Field(1 << 34, ge=1)  # pixels x samples per pixel (max_spp if adaptive)
    max_live_jobs: int = Field(1000, ge=1)  # live (queued or rendering) jobs of one token name
    max_farm_jobs: int = Field(10_000, ge=1)  # live jobs of all users (the reconciler's reach)
    # a progressive job keeps every tile's sums in Redis between passes: up to 52 bytes a pixel
    # (after pass 1 every pixel's float64 sum and sum of squares, and its sample count), so 4K
    # UHD is ~460 MB at worst
    max_progressive_pixels: int = Field(3840 * 2160, ge=1)
    # caustics.photons: the photon map is built by one worker and stored in Redis for the job
    # (36 bytes a stored photon: the 400k-photon demo's map is 9.9 MB)
    max_photons: int = Field(4_000_000, ge=1)
    header_timeout_s: float = Field(10.0, gt=0)  # a request's head must arrive within this
    body_timeout_s: float = Field(30.0, gt=0)  # longest wait for the next chunk of a body
    # -- authentication: a token named "admin" with this value is made sure of at start (a
    # Kubernetes Secret, say; changing it rotates the token); at least 32 characters
    admin_token: SecretStr | None = Field(None, min_length=32)
    session_ttl_s: float = Field(24 * 3600.0, gt=0)  # a dashboard session unused this long ends
    # origins besides the Host a request was sent to that may change state (a proxy that
    # rewrites Host): "https://farm.example.com"
    trusted_origins: tuple[str, ...] = ()

    @classmethod
    def from_env(cls, environ: Mapping[str, str] | None = None) -> Settings:
        """Settings from the environment; unset variables keep their defaults."""
        env = os.environ if environ is None else environ
        values: dict[str, str | bool | tuple[str, ...]] = {}
        for var, field in ENV.items():
            raw = env.get(var)
            if raw is None or raw == "":
                continue
            if field in LISTS:
                values[field] = tuple(x.strip() for x in raw.split(",") if x.strip())
            elif field == "assembler":
                values[field] = raw.strip().lower() not in ("0", "false", "no", "off")
            else:
                values[field] = raw
        return cls.model_validate(values)


@lru_cache
def get_settings() -> Settings:
    """The process's settings from its environment, read once on first use."""
    return Settings.from_env()
