"""viewer.server: the exact port or an error naming it, and websockets only from our own pages.

These tests start a real viser server through the adapter; they fail when a viser upgrade moves
what the adapter reaches into (the websocket server's request hook), so the app never serves
unguarded by accident.
"""

from __future__ import annotations

import socket
import time
from pathlib import Path

import pytest
import viser
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from store.errors import ConfigError
from tests.viewer.handshake import status_line, upgrade_request
from viewer.server import VISER_VERSION, printed_addresses, start_server

PYPROJECT = Path(__file__).resolve().parents[2] / "pyproject.toml"


@pytest.fixture
def served():
    refused: list[str] = []
    s = start_server("127.0.0.1", 0, allow_origins=["http://cell-7.example:9000"], on_refused=refused.append)
    s.refused_seen = refused  # type: ignore[attr-defined]
    yield s
    s.server.stop()


def _open(port: int, origin: str | None):
    kwargs = {} if origin is None else {"origin": origin}
    return connect(f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{viser.__version__}"], open_timeout=10, **kwargs)


def test_the_adapter_matches_the_locked_viser():
    assert viser.__version__ == VISER_VERSION, "viewer/server.py reaches into viser: re-check it for this version"
    assert f'"viser=={VISER_VERSION}"' in PYPROJECT.read_text()


def test_a_foreign_origin_is_refused(served):
    with pytest.raises(InvalidStatus) as refused:
        _open(served.port, "http://evil.example")
    assert refused.value.response.status_code == 403
    assert served.refused_seen == ["http://evil.example"]
    assert served.server.get_clients() == {}


def test_our_own_addresses_and_allowed_origins_connect(served):
    for origin in (f"http://127.0.0.1:{served.port}", f"http://localhost:{served.port}", "http://cell-7.example:9000"):
        ws = _open(served.port, origin)
        assert ws.recv(timeout=10)  # viser starts sending the scene state
        ws.close()
    assert served.refused_seen == []


def test_the_same_host_on_another_port_is_foreign(served):
    with pytest.raises(InvalidStatus):
        _open(served.port, f"http://127.0.0.1:{served.port + 1}")


def test_the_page_itself_is_still_served(served):
    import urllib.request

    with urllib.request.urlopen(f"http://127.0.0.1:{served.port}/", timeout=10) as response:
        assert response.status == 200 and b"<html" in response.read().lower()


def test_a_busy_port_is_an_error_naming_it():
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(ConfigError, match=f"--port {port}: already in use"):
            start_server("127.0.0.1", port)


def test_printed_addresses():
    assert printed_addresses("127.0.0.1", 80) == ["http://127.0.0.1:80", "http://localhost:80"]
    assert printed_addresses("::1", 80)[0] == "http://[::1]:80"
    wildcard = printed_addresses("0.0.0.0", 80)
    assert "http://0.0.0.0:80" not in wildcard and "http://127.0.0.1:80" in wildcard
    assert printed_addresses("10.1.2.3", 80) == ["http://10.1.2.3:80"]


def test_allowed_origins_are_compared_as_browsers_send_them():
    """Scheme and host in any case, the default port and a trailing / written or not: one origin."""
    served = start_server("127.0.0.1", 0, allow_origins=["HTTP://Cell-7.Example:80/"], on_refused=None)
    try:
        ws = _open(served.port, "http://cell-7.example")
        assert ws.recv(timeout=10)
        ws.close()
    finally:
        served.server.stop()


def test_an_allow_origin_that_is_not_an_origin_is_refused_before_serving():
    with pytest.raises(ConfigError, match="--allow-origin 'http://cell-7/app': an origin has no path"):
        start_server("127.0.0.1", 0, allow_origins=["http://cell-7/app"])


@pytest.mark.parametrize(
    ("headers", "problem"),
    [
        (["Origin: {own}", "Origin: {own}"], "2 Origin headers (one expected)"),
        (["Origin: http://evil.example", "Origin: {own}"], "2 Origin headers (one expected)"),
        (["Origin: {own}", "Host: 127.0.0.1"], "2 Host headers (one expected)"),
        (["Upgrade: websocket"], "2 Upgrade headers (one expected)"),
        (["Sec-WebSocket-Version: 13"], "2 Sec-WebSocket-Version headers (one expected)"),
        (["Origin: http://cell-7.example:9000/path"], "an Origin that is not an origin ("),
        (["Origin: javascript:alert(1)"], "an Origin that is not an origin ("),
    ],
)
def test_a_malformed_handshake_is_answered_400_and_reported_once(headers, problem):
    malformed: list[str] = []
    served = start_server("127.0.0.1", 0, on_refused=None, on_malformed=malformed.append)
    try:
        own = served.addresses[0]
        request = upgrade_request(served.port, *(h.format(own=own) for h in headers))
        assert status_line(served.port, request) == b"HTTP/1.1 400 Bad Request"
        assert len(malformed) == 1 and problem in malformed[0] and malformed[0].endswith("answered 400")
        assert served.server.get_clients() == {}
        ws = _open(served.port, own)  # and the server goes on serving
        assert ws.recv(timeout=10)
        ws.close()
    finally:
        served.server.stop()


def test_a_request_that_is_not_http_is_one_line_and_a_bare_connection_none():
    malformed: list[str] = []
    served = start_server("127.0.0.1", 0, on_refused=None, on_malformed=malformed.append)
    try:
        socket.create_connection(("127.0.0.1", served.port), timeout=10).close()
        assert status_line(served.port, b"HELLO \x1b[2J\r\n\r\n") == b""  # closed unanswered
        deadline = time.monotonic() + 60  # reported once the server sees the connection closed
        while not malformed and time.monotonic() < deadline:
            time.sleep(0.05)
        assert malformed == [
            "a request that is not valid HTTP (invalid HTTP request line: HELLO \\x1b[2J): connection closed"
        ]
        ws = _open(served.port, None)  # and the server goes on serving
        assert ws.recv(timeout=10)
        ws.close()
    finally:
        served.server.stop()
