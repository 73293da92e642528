"""Zenoh exposure: loopback-only listeners by default, TLS endpoints, user/password with access control.

Real sessions on loopback: the daemon's ``ZenohPublisher`` on one side, a client session on the
other; the listening sockets are read from ``/proc/net/tcp*`` (what ``ss -ltn`` shows) for the
sockets this process holds. Certificates are made for each test with the ``openssl`` command.
"""

from __future__ import annotations

import ipaddress
import json
import os
import shutil
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import zenoh
from polling import wait_until
from zenoh_support import Collector, free_port

from service.config.model import ZenohConfig, ZenohTls
from service.hub import Hub
from service.publishers.zenoh import ZenohPublisher
from service.publishers.zenoh_session import listen_endpoints, session_config
from service.types import CameraInfo, CountSnapshot

pytestmark = pytest.mark.timeout(60)


# -- listening sockets of this process ----------------------------------------------------------
def _socket_inodes() -> set[str]:
    inodes = set()
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    return inodes


def _address(hex_addr: str) -> tuple[ipaddress.IPv4Address | ipaddress.IPv6Address, int]:
    """``/proc/net/tcp`` notation (``0100007F:1F90``, host byte order per 32-bit word) -> (ip, port)."""
    host, port = hex_addr.split(":")
    raw = bytes.fromhex(host)
    words = b"".join(raw[i : i + 4][::-1] for i in range(0, len(raw), 4))
    ip = ipaddress.IPv4Address(words) if len(words) == 4 else ipaddress.IPv6Address(words)
    return ip, int(port, 16)


def bound_sockets() -> dict[str, tuple[str, ipaddress.IPv4Address | ipaddress.IPv6Address, int]]:
    """inode -> (table, ip, port) for this process's listening TCP sockets and bound UDP sockets."""
    mine = _socket_inodes()
    out = {}
    for table in ("tcp", "tcp6", "udp", "udp6"):
        with open(f"/proc/net/{table}", encoding="ascii") as fh:
            for line in fh.read().splitlines()[1:]:
                fields = line.split()
                local, state, inode = fields[1], fields[3], fields[9]
                if inode not in mine or (table.startswith("tcp") and state != "0A"):  # 0A: LISTEN
                    continue
                ip, port = _address(local)
                out[inode] = (table, ip, port)
    return out


def make_hub() -> Hub:
    return Hub([CameraInfo(id="cam0", name="cam0", source="file:cam0.mp4")])


def snapshot(count: int, frame: int) -> CountSnapshot:
    return CountSnapshot("cam0", count, float(count), time.time(), frame, ())


def client_session(endpoint: str, **extra: object) -> zenoh.Session:
    """A client-mode session (no listener) to ``endpoint``; ``extra`` are zenoh config keys."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("connect/timeout_ms", "2000")
    for key, value in extra.items():
        conf.insert_json5(key, json.dumps(value))
    return zenoh.open(conf)


def latest_count(session: zenoh.Session) -> list[dict[str, object]]:
    """The daemon's answers to a query of ``occupancy/cam0/count`` (its latest count)."""
    replies = session.get("occupancy/cam0/count", timeout=5.0)
    return [json.loads(r.ok.payload.to_bytes()) for r in replies if r.ok is not None]


def receives_a_count(pub: ZenohPublisher, session: zenoh.Session) -> dict[str, object]:
    """Subscribe on ``session`` and publish counts until one arrives; returns it."""
    got = Collector()
    sub = session.declare_subscriber("occupancy/*/count", got)
    cam = pub.hub.get("cam0")
    assert cam is not None
    frame = [100]

    def arrived() -> bool:
        frame[0] += 1
        cam.counts.publish(snapshot(4, frame[0]))
        return got.wait_for(lambda: bool(got.on("/count")), 0.3)

    try:
        assert wait_until(arrived, 15), "no count reached the subscriber"
    finally:
        sub.undeclare()
    return got.json_on("/count")[-1]


# -- the default: loopback only -------------------------------------------------------------------
@pytest.mark.parametrize(
    ("mode", "expected"),
    [("peer", ["tcp/127.0.0.1:0"]), ("router", ["tcp/127.0.0.1:7447"]), ("client", [])],
)
def test_default_listen_endpoints_are_loopback_in_the_effective_config(
    mode: str, expected: list[str]
) -> None:
    cfg = ZenohConfig(mode=mode)  # type: ignore[arg-type]
    assert listen_endpoints(cfg) == expected
    conf = session_config(cfg)
    assert json.loads(conf.get_json("listen/endpoints")) == expected  # not zenoh's tcp/[::]:...
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False


def test_a_default_daemon_session_listens_on_loopback_only() -> None:
    before = bound_sockets()
    hub = make_hub()
    with ZenohPublisher(hub, ZenohConfig()) as pub:  # mode peer, no listen endpoint given
        assert pub.wait_open(10)
        new = {k: v for k, v in bound_sockets().items() if k not in before}
        tcp = [v for v in new.values() if v[0].startswith("tcp")]
        assert tcp, f"the peer should listen on loopback (for local clients): {new}"
        exposed = [v for v in new.values() if not v[1].is_loopback]
        assert exposed == [], f"Zenoh listens beyond loopback by default: {exposed}"
        # and a local client reaches it on the port the kernel gave
        port = tcp[0][2]
        session = client_session(f"tcp/127.0.0.1:{port}")
        try:
            assert receives_a_count(pub, session)["camera"] == "cam0"
        finally:
            session.close()


def test_opening_to_the_network_takes_an_explicit_endpoint() -> None:
    port = free_port()
    cfg = ZenohConfig(listen=[f"tcp/0.0.0.0:{port}"])
    assert json.loads(session_config(cfg).get_json("listen/endpoints")) == [f"tcp/0.0.0.0:{port}"]


# -- TLS ------------------------------------------------------------------------------------------
@dataclass
class Pki:
    ca: Path
    cert: Path
    key: Path


def _openssl(*args: str, cwd: Path) -> None:
    done = subprocess.run(["openssl", *args], cwd=cwd, capture_output=True, text=True, timeout=30)
    assert done.returncode == 0, done.stderr


@pytest.fixture
def pki(tmp_path: Path) -> Iterator[Pki]:
    """A throwaway CA and a server certificate for localhost / 127.0.0.1 signed by it (EC P-256)."""
    if shutil.which("openssl") is None:
        pytest.skip("the openssl command is not installed (needed to make test certificates)")
    ec = ("-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes")
    _openssl(
        "req",
        "-x509",
        *ec,
        "-keyout",
        "ca.key",
        "-out",
        "ca.pem",
        "-days",
        "2",
        "-subj",
        "/CN=test CA",
        cwd=tmp_path,
    )
    _openssl("req", *ec, "-keyout", "srv.key", "-out", "srv.csr", "-subj", "/CN=localhost", cwd=tmp_path)
    (tmp_path / "ext.cnf").write_text(
        "subjectAltName=DNS:localhost,IP:127.0.0.1\nbasicConstraints=CA:FALSE\n"
        "keyUsage=digitalSignature\nextendedKeyUsage=serverAuth\n"
    )
    _openssl(
        "x509", "-req", "-in", "srv.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial",
        "-out", "srv.pem", "-days", "2", "-extfile", "ext.cnf", cwd=tmp_path,
    )  # fmt: skip
    yield Pki(tmp_path / "ca.pem", tmp_path / "srv.pem", tmp_path / "srv.key")


def test_tls_endpoint_serves_counts_to_a_client_that_trusts_the_ca(pki: Pki) -> None:
    port = free_port()
    cfg = ZenohConfig(
        listen=[f"tls/127.0.0.1:{port}"],
        tls=ZenohTls(listen_certificate=pki.cert, listen_private_key=pki.key),
        publish_video=False,
    )
    with ZenohPublisher(make_hub(), cfg) as pub:
        assert pub.wait_open(10)
        session = client_session(
            f"tls/localhost:{port}", **{"transport/link/tls": {"root_ca_certificate": str(pki.ca)}}
        )
        try:
            assert receives_a_count(pub, session)["count"] == 4
            assert latest_count(session)[0]["camera"] == "cam0"
            links = [str(link) for link in session.info.links()]
            assert links and all("tls/" in link for link in links), links
        finally:
            session.close()
        # without the CA the server is not trusted; plain TCP to the TLS port is no Zenoh link either
        with pytest.raises(zenoh.ZError):
            client_session(f"tls/localhost:{port}").close()
        with pytest.raises(zenoh.ZError):
            client_session(f"tcp/127.0.0.1:{port}").close()


# -- user/password authentication and access control (zenoh.config_file) -------------------------
ACCESS = """{
  transport: { auth: { usrpwd: { dictionary_file: "USERS" } } },
  access_control: {
    enabled: true,
    default_permission: "deny",
    rules: [
      { id: "viewers-ask", permission: "allow", flows: ["ingress"],
        messages: ["declare_subscriber", "query"], key_exprs: ["occupancy/**"] },
      { id: "viewers-get", permission: "allow", flows: ["egress"],
        messages: ["put", "reply"], key_exprs: ["occupancy/**"] },
    ],
    subjects: [{ id: "viewers", usernames: ["viewer"] }],
    policies: [{ rules: ["viewers-ask", "viewers-get"], subjects: ["viewers"] }],
  },
}
"""


def test_config_file_gives_password_authentication_and_access_control(tmp_path: Path) -> None:
    users = tmp_path / "users.txt"
    users.write_text("viewer:correct-horse\n")
    users.chmod(0o600)
    conf_file = tmp_path / "zenoh.json5"
    conf_file.write_text(ACCESS.replace("USERS", str(users)))
    port = free_port()
    cfg = ZenohConfig(listen=[f"tcp/127.0.0.1:{port}"], config_file=conf_file, publish_video=False)
    endpoint = f"tcp/127.0.0.1:{port}"
    with ZenohPublisher(make_hub(), cfg) as pub:
        assert pub.wait_open(10)
        viewer = client_session(
            endpoint, **{"transport/auth/usrpwd": {"user": "viewer", "password": "correct-horse"}}
        )
        try:
            assert receives_a_count(pub, viewer)["camera"] == "cam0"
            assert latest_count(viewer)[0]["count"] == 4
        finally:
            viewer.close()
        for creds in ({}, {"transport/auth/usrpwd": {"user": "viewer", "password": "wrong"}}):
            with pytest.raises(zenoh.ZError):
                client_session(endpoint, **creds).close()
