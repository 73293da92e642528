"""Two ``Host`` headers: 400 (RFC 9112, 3.2), whichever comes first and whatever the Host policy.

Requests written by hand on a raw socket (HTTP clients refuse to send two Host headers) to the real
app on a real uvicorn server.
"""

from __future__ import annotations

import json
import socket
from collections.abc import Callable

import pytest
from api_support import Live

EVIL = "evil.example"


def request(port: int, head_lines: list[str]) -> tuple[int, bytes]:
    """``GET`` with exactly these header lines, HTTP/1.1, connection closed -> (status, body)."""
    lines = ["GET /api/v1/cameras HTTP/1.1", *head_lines, "Connection: close"]
    with socket.create_connection(("127.0.0.1", port), timeout=5) as sock:
        sock.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
        data = b""
        while chunk := sock.recv(4096):
            data += chunk
    head, _, body = data.partition(b"\r\n\r\n")
    return int(head.split(b" ", 2)[1]), body


def assert_bad_request(status: int, body: bytes) -> None:
    assert status == 400, (status, body)
    doc = json.loads(body)
    assert doc["error"] == "bad_request" and "2 Host headers" in doc["detail"], doc


@pytest.mark.parametrize(
    "hosts",
    [("127.0.0.1", EVIL), (EVIL, "127.0.0.1"), ("localhost", "localhost")],
    ids=["allowed-first", "foreign-first", "same-twice"],
)
def test_two_host_headers_get_400(live: Live, hosts: tuple[str, str]) -> None:
    port = live.server.port
    assert_bad_request(*request(port, [f"Host: {hosts[0]}:{port}", f"Host: {hosts[1]}:{port}"]))
    status, _ = request(port, [f"Host: 127.0.0.1:{port}"])
    assert status == 200  # one Host: served as before


def test_two_host_headers_get_400_with_the_host_check_off_and_on_a_websocket(
    serve: Callable[..., Live],
) -> None:
    live = serve(allowed_hosts=["*"])
    port = live.server.port
    assert_bad_request(*request(port, [f"Host: {EVIL}", f"Host: 127.0.0.1:{port}"]))
    upgrade = ["Upgrade: websocket", "Connection: Upgrade", "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==",
               "Sec-WebSocket-Version: 13"]  # fmt: skip
    lines = ["GET /api/v1/cameras/cam0/events HTTP/1.1", f"Host: 127.0.0.1:{port}", f"Host: {EVIL}", *upgrade]
    with socket.create_connection(("127.0.0.1", port), timeout=5) as sock:
        sock.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
        data = b""
        while b"\r\n\r\n" not in data and (chunk := sock.recv(4096)):
            data += chunk
    assert data.split(b" ", 2)[1] == b"400", data[:200]
