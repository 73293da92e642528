"""FastAPI dependencies as ``Annotated`` aliases: the context, the camera from the path, the token."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Path, Request
from fastapi.security import APIKeyQuery, HTTPAuthorizationCredentials, HTTPBearer
from starlette.requests import HTTPConnection

from service.api.auth import token_ok
from service.api.context import ApiContext
from service.api.errors import unauthorized, unknown_camera
from service.hub import CameraHub

_bearer = HTTPBearer(auto_error=False, description="API token, when one is configured.")
_query_token = APIKeyQuery(
    name="token", auto_error=False, description="API token for browsers (WebSocket, <img>)."
)


async def get_context(conn: HTTPConnection) -> ApiContext:
    ctx: ApiContext = conn.app.state.api
    return ctx


Context = Annotated[ApiContext, Depends(get_context)]


async def require_token(
    request: Request,
    ctx: Context,
    _bearer_credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
    _query_credentials: Annotated[str | None, Depends(_query_token)],
) -> None:
    """401 unless the request carries the configured token (a no-op when none is configured)."""
    if not token_ok(ctx.token, request):
        raise unauthorized("missing or wrong token")


Authorized = Depends(require_token)

CameraIdPath = Annotated[
    str,
    Path(
        description="Camera id.", min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_-]+$", examples=["cam0"]
    ),
]


async def get_camera(camera_id: CameraIdPath, ctx: Context) -> CameraHub:
    cam = ctx.hub.get(camera_id)
    if cam is None:
        raise unknown_camera(camera_id)
    return cam


Camera = Annotated[CameraHub, Depends(get_camera)]
