"""GET /: the dashboard, static files (no build step) that read the API.

GET /                      index.html
GET /dashboard/{name}      the page's scripts and style sheet (service/dashboard/{name})
"""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import FileResponse

from ..errors import not_found

router = APIRouter(tags=["dashboard"])
FOLDER = Path(__file__).resolve().parent.parent / "dashboard"
PAGE = FOLDER / "index.html"
TYPES = {
    ".js": "text/javascript",
    ".css": "text/css",
    ".svg": "image/svg+xml",
    ".png": "image/png",
}
# Revalidate each time (the ETag makes that a 304): a new version shows on the next reload.
HEADERS = {"Cache-Control": "no-cache", "X-Content-Type-Options": "nosniff"}


@router.get("/", response_class=FileResponse, include_in_schema=False)
def dashboard() -> FileResponse:
    return FileResponse(PAGE, media_type="text/html", headers=HEADERS)


@router.get("/dashboard/{name}", response_class=FileResponse, include_in_schema=False)
def dashboard_file(name: str) -> FileResponse:
    """One file of the dashboard folder, by plain name (no sub-folders, no dot files)."""
    path = FOLDER / name
    media = TYPES.get(path.suffix)
    if media is None or name.startswith(".") or "/" in name or "\\" in name or not path.is_file():
        raise not_found("dashboard file", name)
    return FileResponse(path, media_type=media, headers=HEADERS)
