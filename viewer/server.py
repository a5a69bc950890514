"""A small adapter over viser's server: the exact port or an error, and only our own pages connect.

viser 1.1.1 moves to the next port when the one asked for is busy, and accepts a websocket from
any ``Origin`` (so any web page an operator opens could connect to the local server, read the
scene and label). :func:`start_server` starts a :class:`viser.ViserServer`, refuses a busy port
with an error naming it, and puts a check in front of the websocket handshake that answers
``403`` to an ``Origin`` that is none of the addresses the server prints (or the ones given with
``--allow-origin``). A client that sends no ``Origin`` (not a browser: scripts, tests) is let in;
browsers always send it.

The check is installed on the ``websockets`` server viser starts, found through viser's server
coroutine: this reaches into viser's private code, so it is pinned to the viser version of the
lock file (:data:`VISER_VERSION`); ``tests/viewer/test_server.py`` fails when viser changes
under it, and :class:`AdapterError` is raised at start-up rather than serving unguarded.
"""

from __future__ import annotations

import asyncio
import http
import ipaddress
import socket
import sys
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import viser

from store.errors import BinpickError, ConfigError

#: the viser version this adapter was written against (``requirements-cpu.lock``)
VISER_VERSION = "1.1.1"
LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")
WILDCARD_HOSTS = ("0.0.0.0", "::", "")


class AdapterError(BinpickError):
    """viser's server is not what this adapter expects (a viser upgrade): nothing is served."""


def _url(host: str, port: int) -> str:
    try:
        if ipaddress.ip_address(host).version == 6:
            host = f"[{host}]"
    except ValueError:
        pass
    return f"http://{host}:{port}"


def machine_addresses(ipv6: bool = False) -> list[str]:
    """This machine's own addresses (the host name, its IP addresses, loopback), best first."""
    names: list[str] = []
    hostname = socket.gethostname()
    family = socket.AF_UNSPEC if ipv6 else socket.AF_INET
    try:
        infos = socket.getaddrinfo(hostname, None, family, socket.SOCK_STREAM)
    except OSError:
        infos = []
    ips = [str(info[4][0]) for info in infos]
    try:  # the address of the default route (no packet is sent)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.connect(("192.0.2.1", 9))
            ips.insert(0, str(s.getsockname()[0]))
    except OSError:
        pass
    for name in [*ips, hostname, "127.0.0.1", "localhost"]:
        loopback = name.startswith("127.") or name == "::1"
        if name and name not in names and (not loopback or name == "127.0.0.1"):
            names.append(name)
    return names


def printed_addresses(host: str, port: int) -> list[str]:
    """The addresses to open the app at (the first is the main one); also the allowed origins."""
    if host in WILDCARD_HOSTS:
        return [_url(h, port) for h in machine_addresses(ipv6=host == "::")]
    if host in LOCAL_HOSTS:
        return [_url(h, port) for h in dict.fromkeys((host, "127.0.0.1", "localhost"))]
    return [_url(host, port)]


@dataclass
class OriginGuard:
    """Which websocket ``Origin`` headers may connect; refusals are counted and reported."""

    allowed: set[str]
    on_refused: Callable[[str], None] | None = None
    refused: list[str] = field(default_factory=list)

    def allows(self, origin: str | None) -> bool:
        return origin is None or origin.rstrip("/") in self.allowed

    def check(self, connection: Any, request: Any) -> Any:
        """A ``websockets`` ``process_request`` step: ``403`` for a websocket from a foreign origin."""
        if str(request.headers.get("Upgrade", "")).lower() != "websocket":
            return None
        origin = request.headers.get("Origin")
        if self.allows(origin):
            return None
        self.refused.append(str(origin))
        if self.on_refused is not None:
            self.on_refused(str(origin))
        return connection.respond(http.HTTPStatus.FORBIDDEN, f"binpick: origin {origin} is not allowed\n")


def _websockets_server(server: viser.ViserServer) -> Any:
    """The ``websockets`` Server inside viser's running server (through its serving coroutine)."""
    ws = getattr(server, "_websock_server", None)
    loop = getattr(ws, "_background_event_loop", None)
    if loop is None:
        raise AdapterError(
            f"viser {viser.__version__}: no websocket event loop found (adapter written for {VISER_VERSION})"
        )

    async def find() -> Any:
        for task in asyncio.all_tasks(loop):
            frame = getattr(task.get_coro(), "cr_frame", None)
            if frame is not None and frame.f_code.co_name == "start_server":
                serving = frame.f_locals.get("serve_future")  # ``async with serve(...)`` gives the Server
                if serving is not None and hasattr(serving, "process_request") and hasattr(serving, "handler"):
                    return serving
        return None

    found = asyncio.run_coroutine_threadsafe(find(), loop).result(timeout=10.0)
    if found is None:
        raise AdapterError(
            f"viser {viser.__version__}: its websocket server was not found (adapter written for {VISER_VERSION})"
        )
    return found


def install_origin_guard(server: viser.ViserServer, guard: OriginGuard) -> None:
    """Put ``guard`` in front of viser's own request handling (static files, then the websocket)."""
    inner = _websockets_server(server)
    original = inner.process_request

    def process_request(connection: Any, request: Any) -> Any:
        refusal = guard.check(connection, request)
        if refusal is not None:
            return refusal
        return original(connection, request) if original is not None else None

    inner.process_request = process_request


@dataclass
class Served:
    """A started server, the addresses it prints and its origin guard."""

    server: viser.ViserServer
    addresses: list[str]
    guard: OriginGuard

    @property
    def port(self) -> int:
        return self.server.get_port()


def _report_refusal(origin: str) -> None:
    print(
        f"binpick serve: refused a websocket from origin {origin} (--allow-origin {origin} lets it in)",
        file=sys.stderr,
        flush=True,
    )


def start_server(
    host: str = "127.0.0.1",
    port: int = 8080,
    allow_origins: Iterable[str] = (),
    on_refused: Callable[[str], None] | None = _report_refusal,
) -> Served:
    """Start viser on exactly ``host:port`` (0: any free port) with the origin check in place.

    Raises :class:`store.errors.ConfigError` naming the port when it is in use.
    """
    if port != 0 and _port_busy(host, port):
        raise ConfigError(f"--port {port}: already in use on {host or '0.0.0.0'} (another binpick serve?)")
    server = viser.ViserServer(host=host, port=port, verbose=False)
    bound = server.get_port()
    if port != 0 and bound != port:  # taken between the check and the bind: viser moved on
        server.stop()
        raise ConfigError(f"--port {port}: already in use on {host or '0.0.0.0'} (another binpick serve?)")
    addresses = printed_addresses(host, bound)
    extra = {o.rstrip("/") for o in allow_origins}
    guard = OriginGuard(set(addresses) | extra, on_refused)
    try:
        install_origin_guard(server, guard)
    except AdapterError:
        server.stop()
        raise
    return Served(server, addresses, guard)


def _port_busy(host: str, port: int) -> bool:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as asyncio's server binds
        try:
            s.bind((host or "0.0.0.0", port))
        except OSError:
            return True
    return False
