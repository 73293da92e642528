"""API errors: one JSON shape, ``{"error": code, "detail": reason}``, for every 4xx/5xx answer."""

from __future__ import annotations

from http import HTTPStatus

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from starlette.exceptions import HTTPException as StarletteHTTPException

from service.api.pages import html_error, route_path


class ApiError(Exception):
    """An error answer: HTTP ``status``, a stable machine ``code`` and a human ``detail``."""

    def __init__(self, status: int, code: str, detail: str, headers: dict[str, str] | None = None) -> None:
        super().__init__(detail)
        self.status, self.code, self.detail, self.headers = status, code, detail, headers


def unknown_camera(camera: str) -> ApiError:
    return ApiError(404, "unknown_camera", f"no camera with id {camera!r}")


def unauthorized(detail: str) -> ApiError:
    return ApiError(401, "unauthorized", detail, {"WWW-Authenticate": 'Bearer realm="occupancy"'})


def error_response(
    status: int, code: str, detail: str, headers: dict[str, str] | None = None
) -> JSONResponse:
    return JSONResponse({"error": code, "detail": detail}, status_code=status, headers=headers)


def _code_for(status: int) -> str:
    if status == 413:
        return "payload_too_large"
    try:
        return HTTPStatus(status).phrase.lower().replace(" ", "_").replace("-", "_")
    except ValueError:
        return "error"


def _validation_reason(exc: RequestValidationError) -> str:
    parts = []
    for err in exc.errors():
        where = ".".join(str(p) for p in err.get("loc", ()) if p != "body") or "request"
        parts.append(f"{where}: {err.get('msg', 'invalid')}")
    return "; ".join(parts) or "invalid request"


def install_error_handlers(app: FastAPI) -> None:
    """Route every error (ours, Starlette's 404/405, validation) to the one JSON shape.

    The exception: a browser navigating to a page URL that is not there gets an HTML 404 page
    (:func:`service.api.pages.html_error`); the API's routes always answer JSON.
    """

    async def on_api_error(request: Request, exc: Exception) -> Response:
        assert isinstance(exc, ApiError)
        page = html_error(request, exc.status, exc.code, exc.detail)
        if page is not None:
            return page
        return error_response(exc.status, exc.code, exc.detail, exc.headers)

    async def on_http_error(request: Request, exc: Exception) -> Response:
        assert isinstance(exc, StarletteHTTPException)
        detail = exc.detail if isinstance(exc.detail, str) else str(exc.detail)
        code = _code_for(exc.status_code)
        page = html_error(request, exc.status_code, code, detail)
        if page is not None:
            return page
        return error_response(exc.status_code, code, detail, dict(exc.headers or {}))

    async def on_validation_error(request: Request, exc: Exception) -> Response:
        assert isinstance(exc, RequestValidationError)
        if route_path(request).startswith("/view/"):  # a malformed camera id: no such camera either
            page = html_error(request, 404, "unknown_camera", "no such camera")
            if page is not None:
                return page
        return error_response(422, "invalid_request", _validation_reason(exc))

    app.add_exception_handler(ApiError, on_api_error)
    app.add_exception_handler(StarletteHTTPException, on_http_error)
    app.add_exception_handler(RequestValidationError, on_validation_error)
