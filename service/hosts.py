"""Hosts and origins in one spelling: what a Host or Origin header, --host, --allow-host or
--allow-origin names, and whether a request's Host or Origin is among those allowed."""

from __future__ import annotations

import ipaddress
from collections.abc import Iterable
from urllib.parse import urlsplit

DEFAULT_PORTS = {"http": 80, "https": 443, "ws": 80, "wss": 443}
WEB_SCHEME = {"http": "http", "https": "https", "ws": "http", "wss": "https"}


def normalize_origin(text: str) -> str | None:
    """`scheme://host[:port]` in one spelling (lower case, default port left out), or None
    when `text` is not an origin (a path, a query, a user, another scheme, "null")."""
    try:
        parts = urlsplit(text.strip())
        port = parts.port
    except ValueError:
        return None
    scheme = parts.scheme.lower()
    if scheme not in ("http", "https") or not parts.hostname or parts.username is not None:
        return None
    if parts.path not in ("", "/") or parts.query or parts.fragment:
        return None
    host = parts.hostname.lower()
    if ":" in host:
        host = f"[{host}]"
    return f"{scheme}://{host}" + ("" if port in (None, DEFAULT_PORTS[scheme]) else f":{port}")


def own_origin(scheme: str, host_header: str | None) -> str | None:
    """The origin a request came to: its scheme (the ASGI scope's: http, https, ws or wss)
    and the host and port it was sent to."""
    if not host_header:
        return None
    return normalize_origin(f"{WEB_SCHEME.get(scheme, 'http')}://{host_header}")


def origin_allowed(
    origin: str, scheme: str, host_header: str | None, allowed: Iterable[str]
) -> bool:
    """Whether `origin` is the request's own (`scheme` and its Host) or one of `allowed`."""
    given = normalize_origin(origin)
    if given is None:
        return False
    return given == own_origin(scheme, host_header) or given in set(allowed)


def host_name(text: str) -> str | None:
    """The name in a Host header (`host[:port]`) in one spelling: lower case, without the
    port, the IPv6 brackets or a final dot; None when `text` is no `host[:port]`."""
    try:
        parts = urlsplit(f"http://{text.strip()}")
        parts.port  # noqa: B018 (read for its ValueError on a bad port)
    except ValueError:
        return None
    if not parts.hostname or parts.username is not None or parts.password is not None:
        return None
    if parts.path or parts.query or parts.fragment:
        return None
    return parts.hostname.lower().removesuffix(".")


def is_loopback_name(name: str) -> bool:
    """Whether `name` (as `host_name` spells it) can only mean this machine: "localhost" or
    a loopback address. No page on another site can rebind such a name to this service."""
    if name == "localhost":
        return True
    try:
        return ipaddress.ip_address(name).is_loopback
    except ValueError:
        return False


def host_allowed(host_header: str | None, served: frozenset[str]) -> bool:
    """Whether a request's Host names this service: a loopback name or one of `served`
    (--host and --allow-host). A request without Host comes from no browser (every browser
    sends one), so no rebinding page sent it."""
    if host_header is None:
        return True
    name = host_name(host_header)
    return name is not None and (is_loopback_name(name) or name in served)
