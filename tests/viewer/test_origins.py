"""viewer.origins: what an origin is (``serve --allow-origin``, a handshake's ``Origin``), written as browsers send it."""

from __future__ import annotations

import pytest

from store.errors import ConfigError
from viewer.origins import OriginError, allowed_origins, normal_origin, parse_origin


@pytest.mark.parametrize(
    ("text", "origin"),
    [
        ("http://cell-7:8080", "http://cell-7:8080"),
        ("HTTP://Cell-7.Example:80/", "http://cell-7.example"),
        ("https://cell-7:443", "https://cell-7"),
        ("https://cell-7:80", "https://cell-7:80"),
        ("http://10.1.2.3:8080", "http://10.1.2.3:8080"),
        ("http://[0:0::1]:8080", "http://[::1]:8080"),
        ("http://my_host", "http://my_host"),
    ],
)
def test_origins_are_written_as_browsers_send_them(text, origin):
    assert parse_origin(text) == origin


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("not a url", "must not contain spaces"),
        ("cell-7:8080", "expected scheme://host[:port]"),
        ("null", "expected scheme://host[:port]"),
        ("ftp://cell-7", "the scheme must be http or https, got 'ftp'"),
        ("http://cell-7/app", "no path"),
        ("http://cell-7//", "no path"),
        ("http://cell-7?x=1", "no query"),
        ("http://cell-7#top", "no query or fragment"),
        ("http://ana@cell-7", "no user name"),
        ("http://cell-7:0", "1..65535, got 0"),
        ("http://cell-7:65536", "1..65535, got 65536"),
        ("http://cell-7:", "1..65535, got ''"),
        ("http://cell-7:80x", "1..65535, got '80x'"),
        ("http://", "host name or an IP address"),
        ("http://a..b", "host name or an IP address"),
        ("http://-cell", "host name or an IP address"),
        ("http://999.0.0.1", "'999.0.0.1' is not an IPv4 address"),
        ("http://[::g]", "is not an IPv6 address"),
        ("http://[::1", "closing ']'"),
        ("http://cell\x1b[2J", "control characters"),
        ("http://" + "a" * 300, "..."),
    ],
)
def test_what_is_not_an_origin_says_why(text, problem):
    with pytest.raises(OriginError) as refused:
        parse_origin(text)
    assert problem in str(refused.value)
    assert len(str(refused.value)) < 200 and "\x1b" not in str(refused.value)


def test_allow_origin_values_are_checked_naming_the_first_bad_one():
    assert allowed_origins(["http://A:8080", "https://b"]) == ["http://a:8080", "https://b"]
    with pytest.raises(ConfigError, match=r"^--allow-origin 'http://b/x': an origin has no path"):
        allowed_origins(["http://a", "http://b/x", "nope"])


def test_an_address_that_is_no_origin_is_compared_as_text():
    assert normal_origin("http://odd host:80/") == "http://odd host:80"
    assert normal_origin("http://127.0.0.1:80") == "http://127.0.0.1"
