"""``ApiServer``: uvicorn in a thread of its own with its own event loop, inside the daemon's process.

:class:`ServerThread` is that thread (the aggregator's endpoint uses it too). It installs no signal
handlers (uvicorn only does so on the main thread, and this is not it): the daemon's wiring module
owns signals and calls :meth:`ApiServer.stop`.

Clients that stop reading are bounded three ways. uvicorn's transports buffer at most their 64 KiB
high-water mark before a send waits (the websockets-sansio implementation, pinned here, has no
write queue of its own; ``ws_max_queue`` is the legacy one's incoming queue); every send waits at most
``http.client_send_timeout_s`` (routes/streams.py, mjpeg.py); and on Linux the listening socket has
``TCP_USER_TIMEOUT`` set to the same time, inherited by every connection, so the kernel drops a
connection whose data the peer has not taken for that long (a zero window included), which also
frees the socket that uvicorn's graceful close (and its ping timeout) would keep waiting on.
"""

from __future__ import annotations

import logging
import math
import socket
import threading
import time
from typing import Self

import uvicorn
from fastapi import FastAPI

from service.api.context import ApiContext
from service.config.model import HttpConfig
from service.errors import OccupancyError

log = logging.getLogger(__name__)

TCP_USER_TIMEOUT: int | None = getattr(socket, "TCP_USER_TIMEOUT", None)
"""The socket option's number; ``None`` where the platform has none (only the send deadlines apply)."""


class ServerThread:
    """A ``uvicorn.Server`` for ``config`` on a socket bound here, run in a daemon thread.

    ``config.port`` 0 binds a free port (see :attr:`port`). ``user_timeout_ms`` sets
    ``TCP_USER_TIMEOUT`` on the listening socket (accepted connections inherit it) where Linux has it.
    """

    def __init__(
        self, config: uvicorn.Config, *, name: str, backlog: int = 128, user_timeout_ms: int | None = None
    ) -> None:
        self.host, self.port = config.host, config.port
        self._name = name
        self._backlog = backlog
        self._user_timeout_ms = user_timeout_ms
        self._server = uvicorn.Server(config)
        self._thread: threading.Thread | None = None
        self._socket: socket.socket | None = None
        self._error: BaseException | None = None

    @property
    def url(self) -> str:
        host = self.host
        if host in ("0.0.0.0", "::", ""):
            host = "127.0.0.1"
        elif ":" in host:
            host = f"[{host}]"
        return f"http://{host}:{self.port}"

    def start(self, timeout: float = 10.0) -> Self:
        """Bind, start serving and return once the server accepts connections."""
        if self._thread is not None:
            raise RuntimeError(f"{type(self).__name__} already started")
        family = socket.AF_INET6 if ":" in self.host else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        if TCP_USER_TIMEOUT is not None and self._user_timeout_ms is not None:
            sock.setsockopt(socket.IPPROTO_TCP, TCP_USER_TIMEOUT, self._user_timeout_ms)
        try:
            sock.bind((self.host, self.port))
        except OSError as err:
            sock.close()
            raise OccupancyError(f"HTTP: cannot listen on {self.host}:{self.port}: {err}") from err
        sock.listen(self._backlog)
        sock.setblocking(False)
        self._socket = sock
        self.port = sock.getsockname()[1]
        self._thread = threading.Thread(target=self._run, name=self._name, daemon=True)
        self._thread.start()
        deadline = time.monotonic() + timeout
        while not self._server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                raise OccupancyError(f"HTTP: server did not start: {self._error or 'timed out'}")
            time.sleep(0.01)
        return self

    def _run(self) -> None:
        try:
            assert self._socket is not None
            self._server.run(sockets=[self._socket])
        except BaseException as err:  # SystemExit from a failed startup included
            self._error = err
            log.exception("HTTP server stopped with an error")

    def _shutdown(self, deadline: float, force_wait_s: float) -> None:
        """Ask uvicorn to exit gracefully until ``deadline`` (monotonic), then force it."""
        thread = self._thread
        if thread is None:
            return
        self._server.should_exit = True
        thread.join(max(0.0, deadline - time.monotonic()))
        if thread.is_alive():
            self._server.force_exit = True
            thread.join(force_wait_s)
        self._thread = None

    def stop(self, timeout: float = 2.0) -> None:
        """Shut down gracefully within ``timeout`` seconds, then force it (1 s more at most)."""
        self._shutdown(time.monotonic() + timeout, 1.0)

    @property
    def open_connections(self) -> int:
        """TCP connections uvicorn holds now (HTTP and WebSocket, closing ones included)."""
        return len(self._server.server_state.connections)

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *_: object) -> None:
        self.stop()


class ApiServer(ServerThread):
    """Serve ``app`` on ``config.host:config.port`` (port 0: a free one, see :attr:`port`)."""

    def __init__(self, app: FastAPI, config: HttpConfig) -> None:
        self.app = app
        self.config = config
        uv_config = uvicorn.Config(
            app,
            host=config.host,
            port=config.port,
            lifespan="on",
            log_level="warning",
            access_log=False,
            ws_per_message_deflate=False,  # H.264 does not compress; deflate would only burn CPU
            ws_max_size=64 * 1024,  # clients send nothing of size
            ws="websockets-sansio",  # sends wait on the transport's flow control (see above)
            # An idle client that does not answer is closed after interval + timeout; one that does
            # not read is caught sooner by the send deadline and TCP_USER_TIMEOUT (see above).
            ws_ping_interval=20.0,
            ws_ping_timeout=20.0,
            timeout_graceful_shutdown=max(
                1, math.ceil(config.shutdown_timeout_s)
            ),  # stop() bounds it exactly
            timeout_keep_alive=15,
            server_header=False,
        )
        super().__init__(
            uv_config,
            name="api-server",
            user_timeout_ms=max(1, round(config.client_send_timeout_s * 1000)),
        )

    def stop(self, timeout: float | None = None) -> None:
        """Close every stream (WebSockets with 1012), then shut down within ``timeout`` seconds."""
        thread = self._thread
        if thread is None:
            return
        timeout = self.config.shutdown_timeout_s if timeout is None else timeout
        deadline = time.monotonic() + timeout
        ctx: ApiContext = self.app.state.api
        ctx.request_stop()
        while thread.is_alive() and time.monotonic() < deadline and self._open_streams(ctx):
            time.sleep(0.02)
        self._shutdown(deadline, 2.0)

    @staticmethod
    def _open_streams(ctx: ApiContext) -> int:
        return sum(ctx.clients.now.values())
