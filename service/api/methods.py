"""``HEAD`` and ``OPTIONS`` for every HTTP route, as a pure ASGI middleware.

FastAPI routes declared with ``@router.get`` answer only ``GET``; load balancers and uptime checkers
send ``HEAD``, and ``OPTIONS`` is how a client asks what a URL allows. Here:

- ``HEAD`` runs the ``GET`` route and sends its status and headers (``Content-Length`` included, as
  the ``GET`` would) without the body. A streamed answer (MJPEG) is ended after its headers: the
  route's generator is cancelled, so it frees what it holds at once.
- ``OPTIONS`` on a URL that a route serves answers **204** with ``Allow`` (the route's methods, plus
  ``HEAD`` next to ``GET`` and ``OPTIONS`` itself), without touching the route, so it needs no token
  (it says nothing but the methods). A CORS preflight never gets here when CORS is configured: the
  CORS middleware, outside this one, answers it. A URL no route serves stays a 404.
- A 405 says the same methods in its ``Allow`` header.

WebSockets and lifespan pass through untouched.
"""

from __future__ import annotations

import asyncio
import contextlib

from starlette.routing import BaseRoute, Match, Mount
from starlette.staticfiles import StaticFiles
from starlette.types import ASGIApp, Message, Receive, Scope, Send

_METHOD_ORDER = ("GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS")
_PROBED = ("GET", "POST", "PUT", "PATCH", "DELETE")


def _probe(scope: Scope, method: str) -> Scope:
    """A fresh scope for matching only (route matching writes into the scope it is given)."""
    return {
        "type": "http",
        "method": method,
        "path": scope.get("path", "/"),
        "root_path": scope.get("root_path", ""),
        "headers": scope.get("headers", []),
        "query_string": scope.get("query_string", b""),
    }


def allowed_methods(routes: list[BaseRoute], scope: Scope) -> list[str]:
    """The methods the routes answer at ``scope``'s path (in a fixed order); empty: none serves it.

    Each route (FastAPI's included routers too) is asked whether it fully matches the path for each
    method; a mounted ``StaticFiles`` folder answers ``GET``. A URL with ``GET`` also answers
    ``HEAD`` (this middleware) and every served URL ``OPTIONS``.
    """
    methods: set[str] = set()
    for route in routes:
        if isinstance(route, Mount) and isinstance(route.app, StaticFiles):
            if route.matches(_probe(scope, "GET"))[0] is not Match.NONE:
                methods.add("GET")
            continue
        for method in _PROBED:
            if method not in methods and route.matches(_probe(scope, method))[0] is Match.FULL:
                methods.add(method)
    if not methods:
        return []
    if "GET" in methods:
        methods.add("HEAD")
    methods.add("OPTIONS")
    return sorted(methods, key=_METHOD_ORDER.index)


class MethodsMiddleware:
    """``HEAD`` through the ``GET`` routes, ``OPTIONS`` with ``Allow``, ``Allow`` on every 405."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        method = scope["method"].upper()
        if method == "OPTIONS":
            allow = self._allow(scope)
            if allow:
                await send(
                    {
                        "type": "http.response.start",
                        "status": 204,
                        "headers": [(b"allow", ", ".join(allow).encode())],
                    }
                )
                await send({"type": "http.response.body", "body": b"", "more_body": False})
                return
        send = self._allow_on_405(scope, send)
        if method == "HEAD":
            await self._head(scope, receive, send)
            return
        await self.app(scope, receive, send)

    def _allow(self, scope: Scope) -> list[str]:
        app = scope.get("app")
        router = getattr(app, "router", None)
        routes = getattr(router, "routes", None)
        return allowed_methods(list(routes), scope) if routes else []

    def _allow_on_405(self, scope: Scope, send: Send) -> Send:
        """``send`` with the ``Allow`` header of a 405 answer set to every method the URL allows."""

        async def wrapped(message: Message) -> None:
            if message["type"] == "http.response.start" and message.get("status") == 405:
                allow = self._allow(scope)
                if allow:
                    headers = [(k, v) for k, v in message.get("headers", []) if k.lower() != b"allow"]
                    message = {**message, "headers": [*headers, (b"allow", ", ".join(allow).encode())]}
            await send(message)

        return wrapped

    async def _head(self, scope: Scope, receive: Receive, send: Send) -> None:
        """Run the ``GET`` route; pass on its status and headers, then end the answer empty."""
        finished = asyncio.Event()
        streaming = False

        async def head_send(message: Message) -> None:
            nonlocal streaming
            if finished.is_set():
                return  # the rest of a streamed body: dropped
            if message["type"] == "http.response.body":
                streaming = bool(message.get("more_body", False))
                await send({"type": "http.response.body", "body": b"", "more_body": False})
                finished.set()
                return
            await send(message)

        task = asyncio.ensure_future(self.app({**scope, "method": "GET"}, receive, head_send))
        waiter = asyncio.ensure_future(finished.wait())
        try:
            await asyncio.wait({task, waiter}, return_when=asyncio.FIRST_COMPLETED)
            if task.done():
                task.result()  # re-raise what the route raised
                return
            if streaming:  # a body that would go on (MJPEG): stop producing it
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await task
            else:
                await task
        finally:
            waiter.cancel()
            if not task.done():
                task.cancel()
