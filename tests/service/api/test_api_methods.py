"""HEAD and OPTIONS on a real uvicorn server (load balancers and uptime checkers send HEAD)."""

from __future__ import annotations

import socket
from collections.abc import Callable

from api_support import Live
from polling import wait_until


def raw_request(live: Live, head: str) -> bytes:
    """Send ``head`` (request line and headers) and read until the server closes: the exact bytes."""
    with socket.create_connection(("127.0.0.1", live.server.port), timeout=10) as sock:
        sock.sendall(head.encode() + b"Connection: close\r\n\r\n")
        data = b""
        while chunk := sock.recv(65536):
            data += chunk
    return data


def test_head_answers_like_get_without_a_body_on_the_same_connection(live: Live) -> None:
    with live.client() as http:
        for path in ("/api/v1/health", "/api/v1/cameras", "/api/v1/cameras/cam0/count", "/openapi.json"):
            get = http.get(path)
            head = http.head(path)
            assert get.status_code == head.status_code == 200, path
            assert head.content == b"", path
            assert head.headers["content-type"] == get.headers["content-type"], path
            if (
                path == "/openapi.json"
            ):  # live documents (uptime, fps, counts) may change length between calls
                assert int(head.headers["content-length"]) == len(get.content), path
            else:
                assert int(head.headers["content-length"]) > 0, path
        # a HEAD for an unknown camera is the GET's 404, with no body either
        missing = http.head("/api/v1/cameras/nope/count")
        assert missing.status_code == 404 and missing.content == b""
        assert http.get("/api/v1/health").json()["status"] in ("ok", "degraded")  # connection still sane
    raw = raw_request(live, "HEAD /api/v1/health HTTP/1.1\r\nHost: 127.0.0.1\r\n")
    status, _, rest = raw.partition(b"\r\n")
    assert status == b"HTTP/1.1 200 OK"
    assert rest.endswith(b"\r\n\r\n")  # headers only: not one byte of body on the wire


def test_head_on_the_mjpeg_stream_ends_after_the_headers_and_frees_its_slot(live: Live) -> None:
    with live.client() as http:
        head = http.head("/api/v1/cameras/cam0/stream.mjpeg")
        assert head.status_code == 200 and head.content == b""
        assert head.headers["content-type"].startswith("multipart/x-mixed-replace")
        snapshot = http.head("/api/v1/cameras/cam0/snapshot.jpg")
        assert snapshot.status_code == 200 and snapshot.headers["content-type"] == "image/jpeg"
        assert int(snapshot.headers["content-length"]) > 0 and snapshot.content == b""
    assert wait_until(lambda: live.ctx.clients.total("mjpeg") == 0, 30), "the HEAD kept its slot"


def test_options_answers_204_with_allow_and_405_says_the_same(live: Live) -> None:
    with live.client() as http:
        for path in ("/api/v1/health", "/api/v1/cameras/cam0/history", "/metrics", "/docs"):
            resp = http.options(path)
            assert resp.status_code == 204, path
            assert resp.headers["allow"] == "GET, HEAD, OPTIONS", path
            assert resp.content == b""
        assert http.options("/no/such/path").status_code == 404
        post = http.post("/api/v1/health")
        assert post.status_code == 405 and post.json()["error"] == "method_not_allowed"
        assert post.headers["allow"] == "GET, HEAD, OPTIONS"


def test_with_a_token_head_needs_it_and_options_does_not(serve: Callable[..., Live]) -> None:
    live = serve(token="s3cret-token", open_health=False)
    with live.client() as http:
        denied = http.head("/api/v1/cameras")
        assert denied.status_code == 401 and denied.content == b""
        assert denied.headers["www-authenticate"].startswith("Bearer")
        allowed = http.head("/api/v1/cameras", headers={"Authorization": "Bearer s3cret-token"})
        assert allowed.status_code == 200 and allowed.content == b""
        options = http.options("/api/v1/cameras")
        assert options.status_code == 204 and options.headers["allow"] == "GET, HEAD, OPTIONS"


def test_a_cors_preflight_is_still_answered_by_cors(serve: Callable[..., Live]) -> None:
    origin = "http://dashboard.example"
    live = serve(cors_origins=[origin])
    with live.client() as http:
        preflight = http.options(
            "/api/v1/cameras",
            headers={"Origin": origin, "Access-Control-Request-Method": "GET"},
        )
        plain = http.options("/api/v1/cameras")
    assert preflight.status_code == 200
    assert preflight.headers["access-control-allow-origin"] == origin
    assert plain.status_code == 204 and plain.headers["allow"] == "GET, HEAD, OPTIONS"
