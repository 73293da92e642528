"""The web pages from ``clients/web``: ``/`` (dashboard), ``/view/{id}`` (viewer), ``/static/...``.

Only two fixed files are served by name; everything under ``/static`` goes through Starlette's
``StaticFiles``, which refuses paths that leave its folder. No path comes from the request otherwise.
"""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import FileResponse

from service.api.deps import Camera, Context
from service.api.errors import ApiError

router = APIRouter(include_in_schema=False)


def _page(root: Path | None, name: str) -> FileResponse:
    path = root / name if root is not None else None
    if path is None or not path.is_file():
        raise ApiError(404, "not_found", f"web page {name} is not installed")
    return FileResponse(path, media_type="text/html", headers={"Cache-Control": "no-cache"})


@router.get("/")
async def dashboard(ctx: Context) -> FileResponse:
    return _page(ctx.web_root, "index.html")


@router.get("/view/{camera_id}")
async def viewer(cam: Camera, ctx: Context) -> FileResponse:
    return _page(ctx.web_root, "view.html")
