"""The one door: who may read or write (tokens, the dashboard's cookie), from which Origin and
to which Host."""

from __future__ import annotations

import enum
import hashlib
import hmac
import html
import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from http.cookies import SimpleCookie
from typing import TYPE_CHECKING, Any, TypeVar
from urllib.parse import parse_qs

from starlette.routing import BaseRoute, Match
from starlette.types import ASGIApp, Receive, Scope, Send

from service.hosts import host_allowed, host_name, normalize_origin, origin_allowed
from service.jsontypes import JSONObject
from service.limits import body_too_large

if TYPE_CHECKING:
    from service.settings import Settings

V = TypeVar("V")

BEARER_SCHEME = "HTTPBearer"  # the bearer token's name in the OpenAPI schema
OPEN_PATHS = frozenset({"/healthz", "/readyz"})  # the probes: no token, any Host
WRITE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})
# A DELETE carries no body and a browser sends one cross-site only after a CORS preflight,
# which this service never grants: the JSON rule is for the methods with a body.
BODY_METHODS = frozenset({"POST", "PUT", "PATCH"})
DASHBOARD_PATH = "/dashboard"
LOGIN_PARAM = "token"  # /dashboard/?token=... once: the browser then keeps the cookie
COOKIE_NAME = "ontime_session"


class Access(enum.IntEnum):
    """What a caller may do; ordered, so that `access >= Access.READ` reads as it says."""

    NONE = 0
    READ = 1  # every GET and both streams; the dashboard without its actions
    WRITE = 2  # everything


@dataclass(frozen=True, slots=True)
class Refusal:
    """An HTTP refusal: status, a sentence saying what to do, and its extra headers."""

    status: int
    detail: str
    headers: tuple[tuple[str, str], ...] = ()


# -- methods ---------------------------------------------------------------------------------


def allowed_methods(routes: Sequence[BaseRoute], scope: Scope) -> frozenset[str] | None:
    """The methods the routes answer at the request's path, or None when the method is one
    of them (or no HTTP route has that path: a 404, the router's business). Every route of
    the path counts: the router alone would name only the first route's methods."""
    methods: set[str] = set()
    for route in routes:
        route_methods = getattr(route, "methods", None)
        if not route_methods:  # a WebSocket route
            continue
        match, _ = route.matches(scope)
        if match is Match.FULL:
            return None
        if match is Match.PARTIAL:
            methods |= set(route_methods)
    return frozenset(methods) if methods else None


def method_not_allowed(method: str, allowed: Iterable[str]) -> Refusal:
    allow = ", ".join(sorted(allowed))
    return Refusal(
        405,
        f"{method} is not a method of this path: it answers {allow}.",
        (("Allow", allow),),
    )


# -- hosts and origins -----------------------------------------------------------------------


def foreign_host(host_header: str) -> Refusal:
    name = host_name(host_header)
    given = f"--allow-host {name}" if name else "--allow-host <name>"
    return Refusal(
        421,
        f"Host {host_header!r} is not a name this service answers to: it answers only to this "
        "machine's loopback names, its --host and the names given with --allow-host, so that "
        "a page on another site cannot reach it through DNS rebinding. If this is the "
        f"service's own name, start it with {given} (or ONTIME_ALLOW_HOST, comma-separated).",
    )


# -- credentials -------------------------------------------------------------------------------


def _same(given: str, expected: str | None) -> bool:
    return expected is not None and hmac.compare_digest(given.encode(), expected.encode())


def cookie_value(token: str) -> str:
    """What the dashboard's cookie holds for `token`: derived from it, never the token itself,
    so that a leaked cookie is no bearer token for the REST writes."""
    return hmac.new(token.encode(), b"ontime dashboard session", hashlib.sha256).hexdigest()


def bearer(authorization: str | None) -> str | None:
    if not authorization:
        return None
    scheme, _, given = authorization.partition(" ")
    return given.strip() if scheme.lower() == "bearer" else None


def token_access(settings: Settings, given: str | None) -> Access:
    """The access a token gives: ONTIME_TOKEN writes, ONTIME_READ_TOKEN reads."""
    if settings.token is None:
        return Access.WRITE
    if given is None:
        return Access.NONE
    if _same(given, settings.token):
        return Access.WRITE
    if _same(given, settings.read_token):
        return Access.READ
    return Access.NONE


def cookie_access(settings: Settings, value: str | None) -> Access:
    if settings.token is None:
        return Access.WRITE
    if value is None:
        return Access.NONE
    if _same(value, cookie_value(settings.token)):
        return Access.WRITE
    if settings.read_token is not None and _same(value, cookie_value(settings.read_token)):
        return Access.READ
    return Access.NONE


def _cookie(cookie_header: str | None) -> str | None:
    if not cookie_header:
        return None
    jar: SimpleCookie = SimpleCookie()
    try:
        jar.load(cookie_header)
    except Exception:  # a malformed Cookie header is no credential
        return None
    morsel = jar.get(COOKIE_NAME)
    return morsel.value if morsel is not None else None


def request_access(settings: Settings, headers: Mapping[str, str], *, write: bool) -> Access:
    """The caller's access. The bearer header counts everywhere; the dashboard's cookie only
    for reads and WebSocket upgrades (a browser cannot send a header there), never for a REST
    write, so that no cookie ever makes a write on its own."""
    access = token_access(settings, bearer(headers.get("authorization")))
    if access is Access.NONE and settings.token is not None and not write:
        access = cookie_access(settings, _cookie(headers.get("cookie")))
    return access


def unauthorized(write: bool) -> Refusal:
    if write:
        detail = "This write needs the header 'Authorization: Bearer <ONTIME_TOKEN>'."
    else:
        detail = (
            "This request needs the header 'Authorization: Bearer <token>' with ONTIME_TOKEN "
            "or ONTIME_READ_TOKEN (a browser opens /dashboard/?token=<token> once)."
        )
    return Refusal(401, detail, (("WWW-Authenticate", "Bearer"),))


def _foreign_origin(origin: str) -> Refusal:
    return Refusal(
        403,
        f"Origin {origin!r} is not this service's own: writes and streams are "
        "refused from other sites. Start the service with --allow-origin "
        f"{normalize_origin(origin) or '<scheme://host:port>'} to allow it.",
    )


READ_ONLY = Refusal(
    403, "The read-only token (ONTIME_READ_TOKEN) cannot write: this write needs ONTIME_TOKEN."
)


def write_refusal(access: Access) -> Refusal | None:
    """Why a caller with `access` may not write, or None when it may."""
    if access is Access.WRITE:
        return None
    return READ_ONLY if access is Access.READ else unauthorized(write=True)


def is_json(content_type: str | None) -> bool:
    media = (content_type or "").split(";", 1)[0].strip().lower()
    return media == "application/json" or (
        media.startswith("application/") and media.endswith("+json")
    )


# -- the middleware ---------------------------------------------------------------------------


class Door:
    """ASGI middleware in front of everything, the dashboard's proxy included. In order:
    a request to a Host that is not this service's gets 421 (when the Host is checked, see
    `Settings.checks_host`; the open routes answer any Host); a write or WebSocket upgrade
    from a foreign Origin gets 403; with ONTIME_TOKEN set, every route but the probes needs a
    token (401; a read-only token on a write, 403); a method the path does not answer gets
    405 with the path's methods in `Allow`; a write with a body needs a JSON content type
    (415). `/dashboard/?token=` trades the token for a cookie."""

    def __init__(self, app: ASGIApp, settings: Settings, routes: Sequence[BaseRoute] = ()) -> None:
        self.app = app
        self.settings = settings
        self.routes = tuple(routes)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        websocket = scope["type"] == "websocket"
        method = "GET" if websocket else str(scope["method"]).upper()
        refusal = self.check(scope, headers, method, websocket)
        if refusal is None and not websocket and method == "GET" and self._is_login(scope):
            await self._login(scope, send)
            return
        if refusal is not None:
            if websocket:
                await _deny_websocket(scope, receive, send, refusal)
            else:
                await _respond(send, refusal)
            return
        await self.app(scope, receive, send)

    def check(
        self, scope: Scope, headers: Mapping[str, str], method: str, websocket: bool
    ) -> Refusal | None:
        """The door's verdict on a request: None to let it in, or the refusal to send."""
        write = method in WRITE_METHODS
        path = str(scope.get("path", ""))
        host = headers.get("host")
        if (
            self.settings.checks_host
            and path not in OPEN_PATHS
            and not host_allowed(host, self.settings.served_hosts)
        ):
            assert host is not None
            return foreign_host(host)
        origin = headers.get("origin")
        if (
            (write or websocket)
            and origin is not None
            and not origin_allowed(
                origin,
                str(scope.get("scheme", "http")),
                headers.get("host"),
                self.settings.allow_origins,
            )
        ):
            return _foreign_origin(origin)
        if path not in OPEN_PATHS and not (self._is_login(scope) and method == "GET"):
            access = request_access(self.settings, headers, write=write)
            if write:
                refusal = write_refusal(access)
                if refusal is not None:
                    return refusal
            elif access is Access.NONE:
                return unauthorized(write=False)
        if not websocket:
            allowed = allowed_methods(self.routes, scope)
            if allowed is not None:
                return method_not_allowed(method, allowed)
        if method in BODY_METHODS and not is_json(headers.get("content-type")):
            got = headers.get("content-type")
            return Refusal(
                415,
                "This write needs the header 'Content-Type: application/json' "
                + (f"(got {got!r})" if got else "(it had none)")
                + "; send '{}' when there is nothing in the body.",
            )
        return None

    def _is_login(self, scope: Scope) -> bool:
        if scope["type"] != "http" or self.settings.token is None:
            return False
        if scope.get("path") not in (DASHBOARD_PATH, DASHBOARD_PATH + "/"):
            return False
        return LOGIN_PARAM in parse_qs(scope.get("query_string", b"").decode("latin-1"))

    async def _login(self, scope: Scope, send: Send) -> None:
        query = parse_qs(scope.get("query_string", b"").decode("latin-1"))
        given = query.get(LOGIN_PARAM, [""])[0]
        access = token_access(self.settings, given)
        if access is Access.NONE:
            await _respond(send, unauthorized(write=False))
            return
        assert self.settings.token is not None
        token = self.settings.token if access is Access.WRITE else self.settings.read_token
        assert token is not None
        secure = "; Secure" if scope.get("scheme") == "https" else ""
        cookie = f"{COOKIE_NAME}={cookie_value(token)}; Path=/; HttpOnly; SameSite=Strict{secure}"
        # A page that moves on by itself rather than a redirect: a redirect that began on
        # another site stays cross-site, and the SameSite=Strict cookie would not go with it.
        target = DASHBOARD_PATH + "/"
        body = (
            "<!doctype html><meta charset='utf-8'>"
            f"<meta http-equiv='refresh' content='0;url={html.escape(target)}'>"
            f"<title>ontime</title><p>Signed in; opening <a href='{html.escape(target)}'>"
            "the dashboard</a>.</p>"
        ).encode()
        await send(
            {
                "type": "http.response.start",
                "status": 200,
                "headers": [
                    (b"content-type", b"text/html; charset=utf-8"),
                    (b"content-length", str(len(body)).encode()),
                    (b"set-cookie", cookie.encode()),
                    (b"cache-control", b"no-store"),
                    (b"referrer-policy", b"no-referrer"),
                ],
            }
        )
        await send({"type": "http.response.body", "body": body})


def _encoded(refusal: Refusal) -> tuple[bytes, list[tuple[bytes, bytes]]]:
    body = json.dumps({"detail": refusal.detail}).encode()
    headers = [
        (b"content-type", b"application/json"),
        (b"content-length", str(len(body)).encode()),
        *((k.lower().encode(), v.encode()) for k, v in refusal.headers),
    ]
    return body, headers


async def _respond(send: Send, refusal: Refusal) -> None:
    body, headers = _encoded(refusal)
    await send({"type": "http.response.start", "status": refusal.status, "headers": headers})
    await send({"type": "http.response.body", "body": body})


async def _deny_websocket(scope: Scope, receive: Receive, send: Send, refusal: Refusal) -> None:
    message = await receive()
    if message["type"] != "websocket.connect":
        return
    if "websocket.http.response" in scope.get("extensions", {}):
        body, headers = _encoded(refusal)
        await send(
            {"type": "websocket.http.response.start", "status": refusal.status, "headers": headers}
        )
        await send({"type": "websocket.http.response.body", "body": body})
    else:  # the server cannot answer in HTTP: closing before accepting is its 403
        await send({"type": "websocket.close", "code": 1008, "reason": refusal.detail[:120]})


# -- the schema ----------------------------------------------------------------------------


def _problem(description: str, example: str) -> JSONObject:
    return {
        "description": description,
        "content": {
            "application/json": {
                "schema": {"$ref": "#/components/schemas/Problem"},
                "example": {"detail": example},
            }
        },
    }


def document_access(schema: dict[str, Any], settings: Settings) -> dict[str, Any]:
    """Write the door's rule, as `settings` make it, into an OpenAPI schema (in place).

    Without ONTIME_TOKEN the bearer token is optional (the service reads no credential: every
    caller may read and write) and no route answers 401; with it, every operation but the
    probes requires it and declares the 401. Every operation but the probes declares the 421
    when the Host is checked (`Settings.checks_host`), every write the 403, every POST and
    DELETE the 413 (a body over the limit, whatever the route), every write with a body the
    415 and every operation with a request body the 400 (a body that is not UTF-8)."""
    for path, item in schema.get("paths", {}).items():
        for method, op in item.items():
            _document_operation(op, path, method.upper(), settings)
    scheme = schema.get("components", {}).get("securitySchemes", {}).get(BEARER_SCHEME)
    if scheme is not None:
        scheme["description"] = _bearer_description(settings.token is not None)
    return schema


def _document_operation(op: dict[str, Any], path: str, verb: str, settings: Settings) -> None:
    """One operation's security and refusals, as `document_access` says (in place)."""
    token = settings.token is not None
    responses = op.setdefault("responses", {})
    if verb not in ("GET", "HEAD", "OPTIONS"):
        responses.setdefault(
            "413",
            _problem(
                f"The body is over {settings.max_body_bytes // 1024} KiB.",
                body_too_large(settings.max_body_bytes),
            ),
        )
    if "requestBody" in op:
        responses.setdefault(
            "400",
            _problem(
                "The body is not text in UTF-8.",
                "The body is not JSON text in UTF-8: send a JSON object.",
            ),
        )
    if path in OPEN_PATHS:
        op.pop("security", None)
        op["responses"] = _sorted(responses)
        return
    write = verb in WRITE_METHODS
    if token:
        op["security"] = [{BEARER_SCHEME: []}]
        responses["401"] = _problem(
            "The request has no valid bearer token.", unauthorized(write).detail
        )
    else:
        op["security"] = [{}, {BEARER_SCHEME: []}]
        responses.pop("401", None)
    if settings.checks_host:
        responses.setdefault(
            "421",
            _problem(
                "The Host header is not a name this service answers to (see --allow-host).",
                foreign_host("evil.example:8000").detail,
            ),
        )
    if write:
        responses["403"] = _problem(
            "The Origin header names another site (see --allow-origin)"
            + (", or the token is the read-only one." if token else "."),
            READ_ONLY.detail if token else _foreign_origin("https://evil.example").detail,
        )
    if verb in BODY_METHODS:
        responses.setdefault(
            "415",
            _problem(
                "The body is not declared JSON.",
                "This write needs the header 'Content-Type: application/json' "
                "(got 'application/x-www-form-urlencoded'); send '{}' when there is "
                "nothing in the body.",
            ),
        )
    op["responses"] = _sorted(responses)


def _bearer_description(token: bool) -> str:
    """The bearer scheme's description, with ONTIME_TOKEN set (`token`) or without."""
    return (
        "With ONTIME_TOKEN set, every route but /healthz and /readyz requires a token: "
        "ONTIME_TOKEN, or ONTIME_READ_TOKEN for the reads and the streams (a browser "
        "signed in at /dashboard/?token= carries it in a cookie for the reads); a "
        "missing or wrong one gets 401. Without ONTIME_TOKEN the service reads no "
        "token: every caller may read and write, and no route answers 401. This "
        "document describes the service "
        + (
            "with ONTIME_TOKEN set."
            if token
            else "without ONTIME_TOKEN; the service's own /openapi.json describes it as it runs."
        )
    )


def _sorted(responses: dict[str, V]) -> dict[str, V]:
    return dict(sorted(responses.items(), key=lambda kv: str(kv[0])))
