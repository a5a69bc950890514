"""Raw HTTP requests to a running viser server, for the handshake tests (a socket, no client library)."""

from __future__ import annotations

import socket


def status_line(port: int, request: bytes, timeout_s: float = 30) -> bytes:
    """The status line a handcrafted request to 127.0.0.1:``port`` is answered with (b"" when the
    server closes the connection without one)."""
    with socket.create_connection(("127.0.0.1", port), timeout=timeout_s) as conn:
        conn.sendall(request)
        reply = b""
        while b"\r\n" not in reply:
            chunk = conn.recv(4096)
            if not chunk:
                break
            reply += chunk
    return reply.split(b"\r\n", 1)[0]


def upgrade_request(port: int, *extra: str) -> bytes:
    """A websocket upgrade request with viser's subprotocol, and ``extra`` header lines."""
    import viser

    lines = [
        "GET / HTTP/1.1",
        f"Host: 127.0.0.1:{port}",
        "Upgrade: websocket",
        "Connection: Upgrade",
        "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==",
        "Sec-WebSocket-Version: 13",
        f"Sec-WebSocket-Protocol: viser-v{viser.__version__}",
        *extra,
    ]
    return ("\r\n".join(lines) + "\r\n\r\n").encode()
