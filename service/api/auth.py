"""Optional bearer token for the API: ``Authorization: Bearer <token>`` or ``?token=<token>``.

The token comes from ``OCCUPANCY_TOKEN`` in the environment, else ``HttpConfig.token``
(:func:`service.config.load.resolve_token`); none set means the API is open. It is kept as a :class:`~pydantic.SecretStr` (never printed, logged or dumped in
clear) and compared in constant time (:func:`hmac.compare_digest`) on its value. HTTP answers 401 with
``WWW-Authenticate: Bearer``; WebSockets are accepted and closed at once with 1008 so that a browser
sees the code and reason (a refused handshake only shows it 1006). ``Host`` and ``Origin`` are checked
before any of this, by :mod:`service.api.hosts`.
"""

from __future__ import annotations

import hmac

from pydantic import SecretStr
from starlette.requests import HTTPConnection


def presented_token(conn: HTTPConnection) -> str | None:
    """The token a request carries: ``Authorization: Bearer ...``, else ``?token=``; ``None`` if none."""
    header = conn.headers.get("authorization", "")
    scheme, _, value = header.partition(" ")
    if scheme.lower() == "bearer" and value.strip():
        return value.strip()
    return conn.query_params.get("token")


def token_ok(expected: SecretStr | None, conn: HTTPConnection) -> bool:
    """Whether ``conn`` carries ``expected`` (always true when no token is configured)."""
    if expected is None:
        return True
    given = presented_token(conn)
    return given is not None and hmac.compare_digest(given.encode(), expected.get_secret_value().encode())
