"""Optional bearer token for the API: ``Authorization: Bearer <token>`` or ``?token=<token>``.

The token comes from ``OCCUPANCY_TOKEN`` in the environment, else ``HttpConfig.token``; none set means
the API is open. Comparison is constant-time (:func:`hmac.compare_digest`). HTTP answers 401 with
``WWW-Authenticate: Bearer``; WebSockets are accepted and closed at once with 1008 so that a browser
sees the code and reason (a refused handshake only shows it 1006).
"""

from __future__ import annotations

import hmac
import os
from urllib.parse import urlsplit

from starlette.requests import HTTPConnection

from service.config.model import HttpConfig

TOKEN_ENV = "OCCUPANCY_TOKEN"


def resolve_token(config: HttpConfig) -> str | None:
    """The token in force: the environment's, else the config's; ``None`` when neither is set."""
    return os.environ.get(TOKEN_ENV) or config.token or None


def presented_token(conn: HTTPConnection) -> str | None:
    header = conn.headers.get("authorization", "")
    scheme, _, value = header.partition(" ")
    if scheme.lower() == "bearer" and value.strip():
        return value.strip()
    return conn.query_params.get("token")


def token_ok(expected: str | None, conn: HTTPConnection) -> bool:
    if expected is None:
        return True
    given = presented_token(conn)
    return given is not None and hmac.compare_digest(given.encode(), expected.encode())


def origin_allowed(conn: HTTPConnection, allowed: list[str]) -> bool:
    """WebSocket ``Origin`` check: none (not a browser), same origin as ``Host``, or in ``allowed``."""
    origin = conn.headers.get("origin")
    if not origin:
        return True
    if "*" in allowed or origin.rstrip("/") in (o.rstrip("/") for o in allowed):
        return True
    host = conn.headers.get("host", "")
    parts = urlsplit(origin)
    return bool(host) and parts.scheme in ("http", "https") and parts.netloc.lower() == host.lower()
