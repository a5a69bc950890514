"""Web origins (``scheme://host[:port]``): the values of ``serve --allow-origin`` and of a
websocket handshake's ``Origin`` header, checked and written one way.

Kept free of viser so that ``binpick serve`` checks its flags before the viewer is imported.
:func:`parse_origin` accepts ``http`` or ``https``, a host name, an IPv4 address or a bracketed
IPv6 address, and an optional port in 1..65535; nothing else (no path, query, fragment or user
name; one trailing ``/`` is allowed). It returns the form a browser sends: scheme and host in
lower case, an IPv6 address compressed, the scheme's default port (80, 443) left out.
"""

from __future__ import annotations

import ipaddress
import re
from collections.abc import Iterable

from store.errors import ConfigError, printable

SCHEMES = {"http": 80, "https": 443}
#: one label of a host name (underscores too: some machines are named so, and browsers accept them)
_LABEL = re.compile(r"[a-z0-9_]([a-z0-9_-]{0,61}[a-z0-9_])?")
_FORM = "expected scheme://host[:port] with http or https, e.g. http://cell-7:8080"


class OriginError(ValueError):
    """Not an origin; ``str()`` says what is wrong (without the value)."""


def parse_origin(text: str) -> str:
    """``text`` as the origin a browser sends; :class:`OriginError` says why it is none."""
    if not text or any(ch.isspace() or not ch.isprintable() for ch in text):
        raise OriginError(f"must not contain spaces or control characters; {_FORM}")
    scheme, sep, rest = text.partition("://")
    if not sep:
        raise OriginError(_FORM)
    scheme = scheme.lower()
    if scheme not in SCHEMES:
        raise OriginError(f"the scheme must be http or https, got {_quoted(scheme)}")
    if "?" in rest or "#" in rest:
        raise OriginError("an origin has no query or fragment (scheme://host[:port])")
    if "@" in rest:
        raise OriginError("an origin has no user name (scheme://host[:port])")
    authority, _, path = rest.partition("/")
    if path:
        raise OriginError("an origin has no path (scheme://host[:port])")
    host, port = _split_port(authority)
    host = _host(host)
    return f"{scheme}://{host}" if port in (None, SCHEMES[scheme]) else f"{scheme}://{host}:{port}"


def allowed_origins(values: Iterable[str]) -> list[str]:
    """``--allow-origin`` values as browsers send them (:func:`parse_origin`).

    Raises :class:`store.errors.ConfigError` naming the first value that is not an origin."""
    out: list[str] = []
    for value in values:
        try:
            out.append(parse_origin(value))
        except OriginError as error:
            raise ConfigError(f"--allow-origin '{printable(value)}': {error}") from None
    return out


def normal_origin(text: str) -> str:
    """``text`` as :func:`parse_origin` writes it, or as it is (less a trailing ``/``) when it is
    not an origin (an address this machine calls itself by, compared as text)."""
    try:
        return parse_origin(text)
    except OriginError:
        return text.rstrip("/")


def _quoted(part: str, limit: int = 60) -> str:
    """A part of the value for a message: quoted, on one line, at most ``limit`` characters."""
    text = printable(part)
    return "'" + (text if len(text) <= limit else text[:limit] + "...") + "'"


def _split_port(authority: str) -> tuple[str, int | None]:
    if authority.startswith("["):
        host, bracket, tail = authority.partition("]")
        if not bracket:
            raise OriginError("an IPv6 address needs its closing ']'")
        host += "]"
    else:
        host, colon, port = authority.partition(":")
        tail = colon + port
    if not tail:
        return host, None
    if not tail.startswith(":") or not tail[1:].isdigit() or not tail[1:].isascii():
        raise OriginError(f"the port must be a number in 1..65535, got {_quoted(tail[1:])}")
    port = int(tail[1:])
    if not 1 <= port <= 65535:
        raise OriginError(f"the port must be a number in 1..65535, got {port}")
    return host, port


def _host(host: str) -> str:
    if host.startswith("["):
        try:
            return f"[{ipaddress.IPv6Address(host[1:-1]).compressed}]"
        except ValueError:
            raise OriginError(f"{_quoted(host)} is not an IPv6 address") from None
    name = host.lower()
    labels = name.split(".")
    if not name or len(name) > 253 or not all(_LABEL.fullmatch(label) for label in labels):
        raise OriginError(f"the host must be a host name or an IP address, got {_quoted(host)}")
    if all(label.isdigit() for label in labels):
        try:
            return str(ipaddress.IPv4Address(name))
        except ValueError:
            raise OriginError(f"{_quoted(host)} is not an IPv4 address") from None
    return name
