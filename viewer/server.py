"""A small adapter over viser's server: the exact port or an error, and only our own pages connect.

viser 1.1.1 moves to the next port when the one asked for is busy, and accepts a websocket from
any ``Origin`` (so any web page an operator opens could connect to the local server, read the
scene and label). :func:`start_server` starts a :class:`viser.ViserServer`, refuses a busy port
with an error naming it, and puts a check in front of the websocket handshake that answers
``403`` to an ``Origin`` that is none of the addresses the server prints (or the ones given with
``--allow-origin``, checked by :func:`viewer.origins.parse_origin`). A client that sends no
``Origin`` (not a browser: scripts, tests) is let in; browsers always send it. A malformed
handshake (a header of :data:`SINGLE_HEADERS` twice, an ``Origin`` that is not an origin) is
answered ``400`` with one line on stderr, and the server goes on serving.

The check is installed on the ``websockets`` server viser starts, found through viser's server
coroutine: this reaches into viser's private code, so it is pinned to the viser version of the
lock file (:data:`VISER_VERSION`); ``tests/viewer/test_server.py`` fails when viser changes
under it, and :class:`AdapterError` is raised at start-up rather than serving unguarded.
"""

from __future__ import annotations

import asyncio
import errno
import http
import ipaddress
import logging
import socket
import sys
import weakref
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import viser
from websockets.exceptions import InvalidMessage

from store.errors import BinpickError, ConfigError, printable
from viewer.origins import OriginError, allowed_origins, normal_origin, parse_origin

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


#: handshake headers that a request may hold once (a second one is a malformed handshake: 400)
SINGLE_HEADERS = ("Host", "Origin", "Upgrade", "Sec-WebSocket-Key", "Sec-WebSocket-Version")
#: characters of a header value shown in a log line
SHOWN_CHARS = 120


def shown(value: str) -> str:
    """A header value for a log line: on one line, control characters escaped, at most
    :data:`SHOWN_CHARS` characters (then ``...``)."""
    text = printable(value)
    return text if len(text) <= SHOWN_CHARS else text[:SHOWN_CHARS] + "..."


@dataclass
class OriginGuard:
    """Which websocket ``Origin`` headers may connect; refusals are counted and reported.

    allowed: origins as :func:`viewer.origins.normal_origin` writes them. on_refused: told each
    refused origin (403); on_malformed: told why a handshake was malformed (400)."""

    allowed: set[str]
    on_refused: Callable[[str], None] | None = None
    refused: list[str] = field(default_factory=list)
    on_malformed: Callable[[str], None] | None = None
    malformed: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.allowed = {normal_origin(o) for o in self.allowed}

    def allows(self, origin: str | None) -> bool:
        if origin is None:
            return True
        try:
            return parse_origin(origin) in self.allowed
        except OriginError:
            return False

    def check(self, connection: Any, request: Any) -> Any:
        """A ``websockets`` ``process_request`` step for a request with an ``Upgrade`` header (a
        websocket handshake): ``400`` when it is malformed (a header of :data:`SINGLE_HEADERS`
        twice, an ``Origin`` that is not an origin), ``403`` from a foreign origin, None (go on)
        otherwise."""
        headers = request.headers
        if not headers.get_all("Upgrade"):  # a plain request (a page, a file): viser's
            return None
        problem = self.malformation(headers)
        if problem is not None:
            self.report_malformed(f"a websocket handshake with {problem}: answered 400")
            return connection.respond(http.HTTPStatus.BAD_REQUEST, f"binpick: {problem}\n")
        origins = headers.get_all("Origin")
        origin = origins[0] if origins else None
        if self.allows(origin):
            return None
        self.refused.append(str(origin))
        if self.on_refused is not None:
            self.on_refused(str(origin))
        return connection.respond(http.HTTPStatus.FORBIDDEN, f"binpick: origin {shown(str(origin))} is not allowed\n")

    def report_malformed(self, what: str) -> None:
        """Count and report (``on_malformed``) a malformed request, ``what`` said in a few words."""
        self.malformed.append(what)
        if self.on_malformed is not None:
            self.on_malformed(what)

    def not_http(self, error: BaseException) -> None:
        """websockets could not parse a request as HTTP (``error``: its ``InvalidMessage``): one line,
        unless the client closed the connection before a whole request (a browser's preconnect, a
        port probe: nothing to say)."""
        cause = error.__cause__
        if isinstance(cause, EOFError):
            return
        self.report_malformed(f"a request that is not valid HTTP ({shown(str(cause or error))}): connection closed")

    @staticmethod
    def malformation(headers: Any) -> str | None:
        """What is wrong with a websocket handshake's headers (None: nothing this guard checks)."""
        for name in SINGLE_HEADERS:
            count = len(headers.get_all(name))
            if count > 1:
                return f"{count} {name} headers (one expected)"
        origins = headers.get_all("Origin")
        if origins and origins[0] != "null":  # "null": a page without an origin (refused: 403)
            try:
                parse_origin(origins[0])
            except OriginError as error:
                return f"an Origin that is not an origin ('{shown(origins[0])}': {error})"
        return None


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


class _HandshakeLog(logging.Filter):
    """On the ``websockets.server`` logger: the "opening handshake failed" record of a request that
    websockets cannot parse as HTTP (a traceback, the raw bytes in it) becomes the guard's one line
    (:meth:`OriginGuard.not_http`); records of other servers and other errors pass unchanged (to
    viser's own filter, which drops every "opening handshake failed" once a server has answered
    its first request: before that they were tracebacks, after it nothing)."""

    def __init__(self) -> None:
        super().__init__()
        self.guards: weakref.WeakKeyDictionary[Any, OriginGuard] = weakref.WeakKeyDictionary()

    def filter(self, record: logging.LogRecord) -> bool:
        error = record.exc_info[1] if record.exc_info else None
        server = getattr(getattr(record, "websocket", None), "server", None)  # the connection's Server
        guard = self.guards.get(server) if server is not None else None
        if guard is None or error is None or not isinstance(error, InvalidMessage):
            return True
        guard.not_http(error)
        return False


_HANDSHAKE_LOG = _HandshakeLog()


def install_origin_guard(server: viser.ViserServer, guard: OriginGuard) -> None:
    """Put ``guard`` in front of viser's own request handling (static files, then the websocket),
    and let it report the requests websockets cannot parse (:class:`_HandshakeLog`)."""
    inner = _websockets_server(server)
    _HANDSHAKE_LOG.guards[inner] = guard
    filters = logging.getLogger("websockets.server").filters
    if _HANDSHAKE_LOG in filters:
        filters.remove(_HANDSHAKE_LOG)
    filters.insert(0, _HANDSHAKE_LOG)  # before viser's, which drops every "opening handshake failed"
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
    try:
        hint = f"--allow-origin {parse_origin(origin)} lets it in"
    except OriginError:  # "null": a page without an origin (a file:// page, a sandboxed frame)
        hint = "a page without an origin cannot be let in"
    print(f"binpick serve: refused a websocket from origin {shown(origin)} ({hint})", file=sys.stderr, flush=True)


def _report_malformed(what: str) -> None:
    print(f"binpick serve: refused {what}", file=sys.stderr, flush=True)


def check_port(host: str, port: int) -> None:
    """Raise :class:`store.errors.ConfigError` unless ``host:port`` can be listened on now (port 0:
    any port of ``host``); binds nothing that outlives the call."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as asyncio's server binds
        try:
            s.bind((host or "0.0.0.0", port))
        except OSError as error:
            if error.errno == errno.EADDRINUSE:
                raise ConfigError(
                    f"--port {port}: already in use on {host or '0.0.0.0'} (another binpick serve?)"
                ) from None
            reason = error.strerror or str(error)
            raise ConfigError(f"--host {printable(host)}: cannot listen there on port {port} ({reason})") from None


def start_server(
    host: str = "127.0.0.1",
    port: int = 8080,
    allow_origins: Iterable[str] = (),
    on_refused: Callable[[str], None] | None = _report_refusal,
    on_malformed: Callable[[str], None] | None = _report_malformed,
) -> Served:
    """Start viser on exactly ``host:port`` (0: any free port) with the origin check in place.

    Raises :class:`store.errors.ConfigError` naming the port when it is in use, or the first of
    ``allow_origins`` that is not an origin (:func:`allowed_origins`).
    """
    extra = allowed_origins(allow_origins)
    check_port(host, port)
    server = viser.ViserServer(host=host, port=port, verbose=False)
    bound = server.get_port()
    if port != 0 and bound != port:  # taken between the check and the bind: viser moved on
        server.stop()
        raise ConfigError(f"--port {port}: already in use on {host or '0.0.0.0'} (another binpick serve?)")
    addresses = printed_addresses(host, bound)
    guard = OriginGuard(set(addresses) | set(extra), on_refused, on_malformed=on_malformed)
    try:
        install_origin_guard(server, guard)
    except AdapterError:
        server.stop()
        raise
    return Served(server, addresses, guard)
