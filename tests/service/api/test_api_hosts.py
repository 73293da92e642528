"""DNS rebinding probes on a live server: the Host allow-list and the Origin allow-list.

A page on ``evil.example`` that resolves to 127.0.0.1 sends ``Host: evil.example`` (and, on a
WebSocket, ``Origin: http://evil.example``); the server must refuse it however the page got there.
HTTP requests go through httpx with the Host header set by hand; WebSocket handshakes are written
on a raw socket so that Host and Origin are exactly what a browser would send.
"""

from __future__ import annotations

import base64
import json
import os
import socket

import pytest
from api_support import Live, read_head

from service.api.hosts import HostPolicy, parse_host_header

EVIL = "evil.example"


def handshake(
    port: int, path: str, *, host: str | None, origin: str | None = None, version: str = "1.1"
) -> tuple[int, bytes]:
    """A WebSocket handshake with these ``Host``/``Origin`` headers -> (status, body of a refusal)."""
    key = base64.b64encode(os.urandom(16)).decode()
    lines = [f"GET {path} HTTP/{version}"]
    if host is not None:
        lines.append(f"Host: {host}")
    lines += [
        "Upgrade: websocket",
        "Connection: Upgrade",
        f"Sec-WebSocket-Key: {key}",
        "Sec-WebSocket-Version: 13",
    ]
    if origin is not None:
        lines.append(f"Origin: {origin}")
    with socket.create_connection(("127.0.0.1", port), timeout=5) as sock:
        sock.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
        data = read_head(sock, 4096)
        head, _, body = data.partition(b"\r\n\r\n")
        status = int(head.split(b" ", 2)[1])
        if status == 101:
            return status, b""
        length = next(
            (
                int(line.split(b":", 1)[1])
                for line in head.split(b"\r\n")
                if line.lower().startswith(b"content-length:")
            ),
            0,
        )
        while len(body) < length:
            chunk = sock.recv(4096)
            if not chunk:
                break
            body += chunk
    return status, body


def assert_refused(status: int, body: bytes, code: int, error: str) -> None:
    assert status == code, (status, body)
    doc = json.loads(body)
    assert doc["error"] == error and doc["detail"], doc


# -- Host ---------------------------------------------------------------------------------------
def test_a_foreign_host_is_refused_with_a_json_reason(live: Live) -> None:
    port = live.server.port
    with live.client() as http:
        for path in ("/api/v1/cameras", "/api/v1/cameras/cam0/count", "/api/v1/health", "/metrics", "/"):
            for host in (EVIL, f"{EVIL}:{port}", "127.0.0.1.evil.example", "localhost.evil.example"):
                resp = http.get(path, headers={"Host": host})
                assert_refused(resp.status_code, resp.content, 421, "host_not_allowed")
                assert resp.headers["content-type"] == "application/json"
        assert EVIL in http.get("/api/v1/cameras", headers={"Host": EVIL}).json()["detail"]


def test_loopback_names_are_served(live: Live) -> None:
    port = live.server.port
    with live.client() as http:
        for host in (f"127.0.0.1:{port}", f"localhost:{port}", "LocalHost", f"[::1]:{port}", "localhost."):
            resp = http.get("/api/v1/cameras", headers={"Host": host})
            assert resp.status_code == 200, (host, resp.text)
            assert [c["id"] for c in resp.json()] == ["cam0"]


def test_a_request_without_a_host_header_is_refused(live: Live) -> None:
    with socket.create_connection(("127.0.0.1", live.server.port), timeout=5) as sock:
        sock.sendall(b"GET /api/v1/cameras HTTP/1.0\r\n\r\n")
        data = b""
        while chunk := sock.recv(4096):
            data += chunk
    head, _, body = data.partition(b"\r\n\r\n")
    assert_refused(int(head.split(b" ", 2)[1]), body, 421, "host_not_allowed")


@pytest.mark.parametrize("kind", ["video", "events"])
def test_a_foreign_host_is_refused_on_the_websockets(live: Live, kind: str) -> None:
    port, path = live.server.port, f"/api/v1/cameras/cam0/{kind}"
    # the rebinding page: Host and Origin both name evil.example (the old check compared them)
    status, body = handshake(port, path, host=f"{EVIL}:{port}", origin=f"http://{EVIL}:{port}")
    assert_refused(status, body, 421, "host_not_allowed")
    status, body = handshake(port, path, host=f"{EVIL}:{port}")  # no Origin: a script, still refused
    assert_refused(status, body, 421, "host_not_allowed")
    assert handshake(port, path, host=f"127.0.0.1:{port}", origin=f"http://127.0.0.1:{port}")[0] == 101
    assert handshake(port, path, host=f"localhost:{port}", origin=f"http://localhost:{port}")[0] == 101


# -- Origin -------------------------------------------------------------------------------------
def test_websocket_origin_is_checked_against_the_allow_list_not_against_host(live: Live) -> None:
    port, path = live.server.port, "/api/v1/cameras/cam0/video"
    good_host = f"127.0.0.1:{port}"
    status, body = handshake(port, path, host=good_host, origin=f"http://{EVIL}")
    assert_refused(status, body, 403, "origin_not_allowed")
    status, body = handshake(port, path, host=good_host, origin=f"http://127.0.0.1:{port + 1}")
    assert_refused(status, body, 403, "origin_not_allowed")  # another local site (other port)
    status, body = handshake(port, path, host=good_host, origin="null")
    assert_refused(status, body, 403, "origin_not_allowed")
    # same-origin pages of any allowed host pass, whichever allowed Host the request names
    assert handshake(port, path, host=good_host, origin=f"http://localhost:{port}")[0] == 101
    assert handshake(port, path, host=good_host)[0] == 101  # no Origin: not a browser


def test_with_the_host_check_off_a_foreign_origin_is_still_refused(serve) -> None:  # type: ignore[no-untyped-def]
    live: Live = serve(allowed_hosts=["*"])
    port, path = live.server.port, "/api/v1/cameras/cam0/events"
    with live.client() as http:
        assert http.get("/api/v1/cameras", headers={"Host": EVIL}).status_code == 200  # "*": any Host
    status, body = handshake(port, path, host=f"{EVIL}:{port}", origin=f"http://{EVIL}:{port}")
    assert_refused(status, body, 403, "origin_not_allowed")


def test_state_changing_requests_from_a_foreign_origin_are_refused(live: Live) -> None:
    port = live.server.port
    with live.client() as http:
        resp = http.post("/api/v1/cameras", headers={"Origin": f"http://{EVIL}"}, content=b"{}")
        assert_refused(resp.status_code, resp.content, 403, "origin_not_allowed")
        # without Origin (not a browser) or from a same-origin page, the request reaches the routes
        assert http.post("/api/v1/cameras", content=b"{}").status_code == 405
        same = {"Origin": f"http://127.0.0.1:{port}"}
        assert http.post("/api/v1/cameras", headers=same, content=b"{}").status_code == 405
        # reads are not origin-checked (CORS keeps their answers from foreign pages)
        assert http.get("/api/v1/cameras", headers={"Origin": f"http://{EVIL}"}).status_code == 200


def test_allowed_hosts_and_origins_are_configurable(serve) -> None:  # type: ignore[no-untyped-def]
    live: Live = serve(
        allowed_hosts=["occupancy.local", "*.site.example"], allowed_origins=["https://dash.example"]
    )
    port, path = live.server.port, "/api/v1/cameras/cam0/events"
    with live.client() as http:
        for host, code in (
            (f"occupancy.local:{port}", 200),
            ("cam1.site.example", 200),
            ("site.example", 421),
            (EVIL, 421),
            ("localhost", 200),
        ):
            assert http.get("/api/v1/cameras", headers={"Host": host}).status_code == code, host
    assert handshake(port, path, host="occupancy.local", origin="https://dash.example")[0] == 101
    host = f"occupancy.local:{port}"
    assert handshake(port, path, host=host, origin=f"http://occupancy.local:{port}")[0] == 101
    assert handshake(port, path, host=host, origin="https://other.example")[0] == 403


def test_cors_origins_are_allowed_on_websockets(serve) -> None:  # type: ignore[no-untyped-def]
    live: Live = serve(cors_origins=["http://dashboard.example/"])
    port, path = live.server.port, "/api/v1/cameras/cam0/events"
    assert handshake(port, path, host=f"127.0.0.1:{port}", origin="http://dashboard.example")[0] == 101


# -- the policy itself (bound to every interface; parsing) -------------------------------------------
def test_bound_to_every_interface_any_ip_literal_is_a_name_of_the_box_but_no_other_name() -> None:
    policy = HostPolicy.build(bind_host="0.0.0.0")
    for host in ("10.0.0.5:8080", "192.168.1.20", "[fe80::1]:8080", "localhost"):
        assert policy.host_allowed(host), host
    for host in ("box.local", EVIL, "10.0.0.5.evil.example", "", None, "a b", "x@10.0.0.5", "[zz]"):
        assert not policy.host_allowed(host), host
    assert policy.origin_allowed("http://10.0.0.5:8080", 8080)
    assert not policy.origin_allowed("http://10.0.0.5:8081", 8080)
    assert not policy.origin_allowed(f"http://{EVIL}:8080", 8080)

    specific = HostPolicy.build(bind_host="10.0.0.5")
    assert specific.host_allowed("10.0.0.5:8080") and specific.host_allowed("127.0.0.1")
    assert not specific.host_allowed("10.0.0.6")


def test_host_header_parsing() -> None:
    assert parse_host_header("Box.Local:8080") == "box.local"
    assert parse_host_header("[::1]:80") == "::1"
    assert parse_host_header("[0:0::1]") == "::1"
    assert parse_host_header("localhost.") == "localhost"
    for bad in (None, "", "a:b:c", "[::1", "host:99999999", "a/b", "user@host"):
        assert parse_host_header(bad) is None, bad
