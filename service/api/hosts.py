"""DNS-rebinding protection: a ``Host`` allow-list and an ``Origin`` allow-list, as an ASGI middleware.

A page on ``evil.example`` whose name is made to resolve to 127.0.0.1 talks to the daemon with the
browser's blessing unless the server refuses requests whose ``Host`` is not one of its own names: every
such request carries ``Host: evil.example``. :class:`HostPolicy` accepts, by default, the loopback names
(``localhost``, ``127.0.0.1``, ``[::1]``), the address the server is bound to and, when it is bound to
every interface (``0.0.0.0``/``::``), any IP address literal (a rebinding page always sends a *name*);
``http.allowed_hosts`` adds names (``*.domain`` for subdomains) and ``*`` turns the check off.

The ``Origin`` of WebSocket handshakes and of state-changing requests (not GET/HEAD/OPTIONS) is then
checked against ``http.allowed_origins`` and ``http.cors_origins``, or else must be a same-origin page of
an allowed host on the server's own port; it is never compared with ``Host`` (which the attacker
chooses too). Requests without ``Origin`` (not from a browser) pass.

A request with more than one ``Host`` header is refused before any of them is looked at (RFC 9112,
section 3.2: 400), whatever the policy: servers and proxies that took different ones would disagree on
which site it is for.

Refusals use the API's JSON error shape: 400 ``bad_request``, 421 ``host_not_allowed``, 403
``origin_not_allowed``; on a WebSocket handshake the same status and body when the server supports the ASGI denial response,
otherwise a plain 403.
"""

from __future__ import annotations

import ipaddress
import json
import re
from collections.abc import Iterable
from dataclasses import dataclass
from urllib.parse import urlsplit

from starlette.datastructures import Headers
from starlette.types import ASGIApp, Receive, Scope, Send

from service.config.model import DEFAULT_PORTS, normalize_host

LOOPBACK_NAMES = ("localhost", "127.0.0.1", "::1")
WILDCARD_BINDS = frozenset({"", "0.0.0.0", "::"})
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})

_HOST_HEADER = re.compile(
    r"^(?:\[(?P<v6>[0-9A-Fa-f:.]+)\]|(?P<name>[^\s:/@\[\]\\]+))(?::(?P<port>\d{1,5}))?$"
)


def parse_host_header(value: str | None) -> str | None:
    """``"Box.local:8080"`` -> ``"box.local"``, ``"[::1]:80"`` -> ``"::1"``; ``None`` when malformed."""
    if not value:
        return None
    match = _HOST_HEADER.match(value.strip())
    if match is None:
        return None
    host = match.group("v6") or match.group("name")
    if match.group("v6") and not _ip(host):
        return None
    return normalize_host(host)


def _ip(host: str) -> ipaddress.IPv4Address | ipaddress.IPv6Address | None:
    try:
        return ipaddress.ip_address(host)
    except ValueError:
        return None


@dataclass(frozen=True)
class HostPolicy:
    """Which ``Host`` and ``Origin`` values a server accepts (see the module docstring)."""

    names: frozenset[str]
    """Exact host names and IP addresses, normalised (lowercase, IPv6 without brackets)."""
    suffixes: tuple[str, ...] = ()
    """``.site.example`` for an allowed ``*.site.example``."""
    any_ip: bool = False
    """Bound to every interface: any IP address literal names this server."""
    any_host: bool = False
    """``*`` in ``allowed_hosts``: the Host check is off."""
    origins: frozenset[str] = frozenset()
    """Listed browser origins, normalised (``scheme://host[:port]``, no default port)."""
    any_origin: bool = False

    @classmethod
    def build(
        cls,
        *,
        bind_host: str,
        allowed_hosts: Iterable[str] = (),
        allowed_origins: Iterable[str] = (),
        cors_origins: Iterable[str] = (),
    ) -> HostPolicy:
        """The policy of a server bound to ``bind_host`` with the config's (validated) lists."""
        names = set(LOOPBACK_NAMES)
        suffixes: list[str] = []
        any_host = False
        for entry in allowed_hosts:
            if entry == "*":
                any_host = True
            elif entry.startswith("*."):
                suffixes.append(entry[1:])
            else:
                names.add(normalize_host(entry))
        bind = bind_host.strip()
        any_ip = bind in WILDCARD_BINDS
        if not any_ip:
            names.add(normalize_host(bind))
        origins = {o.rstrip("/") for o in (*allowed_origins, *cors_origins)}
        return cls(
            names=frozenset(names),
            suffixes=tuple(suffixes),
            any_ip=any_ip,
            any_host=any_host,
            origins=frozenset(origins - {"*"}),
            any_origin="*" in origins,
        )

    def name_allowed(self, host: str) -> bool:
        """Whether the normalised ``host`` is one of this server's names (``*`` not considered)."""
        if host in self.names or any(host.endswith(s) and len(host) > len(s) for s in self.suffixes):
            return True
        ip = _ip(host)
        return ip is not None and (ip.is_loopback or self.any_ip)

    def host_allowed(self, header: str | None) -> bool:
        """Whether a request with this ``Host`` header is served (a missing or malformed one is not)."""
        if self.any_host:
            return True
        host = parse_host_header(header)
        return host is not None and self.name_allowed(host)

    def origin_allowed(self, origin: str | None, server_port: int | None) -> bool:
        """Whether a browser page from ``origin`` may open WebSockets or send state-changing requests.

        ``None`` (no ``Origin``: not a browser) passes; listed origins pass; otherwise the origin must be
        ``http(s)://`` an allowed host name on ``server_port`` (the port the server accepted it on).
        """
        if origin is None:
            return True
        origin = origin.strip().rstrip("/")
        if self.any_origin or origin.lower() in self.origins:
            return True
        parts = urlsplit(origin)
        scheme = parts.scheme.lower()
        try:
            port = parts.port
        except ValueError:
            return False
        if scheme not in DEFAULT_PORTS or not parts.hostname or parts.path or parts.username is not None:
            return False
        port = DEFAULT_PORTS[scheme] if port is None else port
        if server_port is not None and port != server_port:
            return False
        return self.name_allowed(normalize_host(parts.hostname))


class HostGuardMiddleware:
    """Refuse HTTP and WebSocket requests whose ``Host`` or ``Origin`` the :class:`HostPolicy` refuses."""

    def __init__(self, app: ASGIApp, policy: HostPolicy) -> None:
        self.app = app
        self.policy = policy

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        kind = scope["type"]
        if kind not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        headers = Headers(scope=scope)
        hosts = headers.getlist("host")
        if len(hosts) > 1:
            reason = f"the request has {len(hosts)} Host headers; HTTP allows one (RFC 9112, 3.2)"
            await _refuse(scope, receive, send, 400, "bad_request", reason)
            return
        host = headers.get("host")
        if not self.policy.host_allowed(host):
            shown = (host or "")[:100]
            reason = (
                f"Host {shown!r} is not a name of this server; add it to http.allowed_hosts"
                if host
                else "the request has no Host header"
            )
            await _refuse(scope, receive, send, 421, "host_not_allowed", reason)
            return
        if kind == "websocket" or scope.get("method", "GET") not in SAFE_METHODS:
            origin = headers.get("origin")
            server = scope.get("server")
            port = int(server[1]) if server and len(server) > 1 and server[1] is not None else None
            if not self.policy.origin_allowed(origin, port):
                reason = f"Origin {(origin or '')[:100]!r} is not allowed; add it to http.allowed_origins"
                await _refuse(scope, receive, send, 403, "origin_not_allowed", reason)
                return
        await self.app(scope, receive, send)


async def _refuse(scope: Scope, receive: Receive, send: Send, status: int, code: str, detail: str) -> None:
    body = json.dumps({"error": code, "detail": detail}).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    if scope["type"] == "http":
        await send({"type": "http.response.start", "status": status, "headers": headers})
        await send({"type": "http.response.body", "body": body})
        return
    message = await receive()  # websocket.connect
    if message["type"] != "websocket.connect":
        return
    if "websocket.http.response" in scope.get("extensions", {}):
        await send({"type": "websocket.http.response.start", "status": status, "headers": headers})
        await send({"type": "websocket.http.response.body", "body": body})
    else:
        await send({"type": "websocket.close", "code": 1008, "reason": code})  # HTTP 403 at the handshake
