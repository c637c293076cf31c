"""The door: tokens on every route but /healthz, the Origin rule, JSON writes, the dashboard."""

from __future__ import annotations

import re
import socket
from collections.abc import Callable
from pathlib import Path

import httpx
import pytest
from websockets.exceptions import InvalidStatus
from websockets.sync.client import ClientConnection, connect

from service.door import COOKIE_NAME
from service.hosts import normalize_origin
from service.settings import SettingsError, build_settings
from tests.service.conftest import Server, free_port, receive

WRITER = {"Authorization": "Bearer s3cret"}
READER = {"Authorization": "Bearer look"}
ROBOT = {"id": "amr-1", "pose": {"x": 0, "y": 0, "theta": 0}}
WAYPOINTS = [{"x": 50, "y": 50, "theta": 0, "duration_s": 60}]


def _mission(srv: Server, headers: dict[str, str] | None = None) -> str:
    assert srv.http.post("/robots", json=ROBOT, headers=headers).status_code == 201
    made = srv.http.post(
        "/missions", json={"robot_id": "amr-1", "waypoints": WAYPOINTS}, headers=headers
    )
    assert made.status_code == 201, made.text
    return str(made.json()["id"])


# --- no cross-site writes -------------------------------------------------------------------


def test_a_form_post_to_cancel_is_415_and_cancels_nothing(
    make_server: Callable[..., Server],
) -> None:
    srv = make_server()
    mission_id = _mission(srv)
    # What a plain HTML form on any site can send, with no preflight: no body, a form type.
    form = srv.http.post(
        f"/missions/{mission_id}/cancel",
        headers={"content-type": "application/x-www-form-urlencoded"},
    )
    assert form.status_code == 415
    assert "Content-Type: application/json" in form.json()["detail"]
    bare = srv.http.post(f"/missions/{mission_id}/cancel")  # no content type at all
    assert bare.status_code == 415
    assert srv.http.get(f"/missions/{mission_id}").json()["status"] != "cancelled"
    # the header is all a cancel needs: no body
    ok = srv.http.post(
        f"/missions/{mission_id}/cancel", headers={"content-type": "application/json"}
    )
    assert ok.status_code == 200 and ok.json()["status"] == "cancelled"


def test_a_robot_posted_as_a_form_is_415(make_server: Callable[..., Server]) -> None:
    srv = make_server()
    r = srv.http.post("/robots", content=b'{"id": "r", "pose": {"x": 1, "y": 1}}',
                      headers={"content-type": "text/plain"})  # fmt: skip
    assert r.status_code == 415 and "'text/plain'" in r.json()["detail"]
    assert srv.http.get("/robots").json() == []


def test_a_websocket_upgrade_from_a_foreign_origin_is_403(
    make_server: Callable[..., Server],
) -> None:
    srv = make_server()
    _mission(srv)
    for path in ("/ws/telemetry", "/ws/alerts"):
        with pytest.raises(InvalidStatus) as refused:
            srv.ws(path, {"Origin": "http://evil.example"}).close()
        assert refused.value.response.status_code == 403
        assert b"evil.example" in refused.value.response.body


def test_a_write_from_a_foreign_origin_is_403(make_server: Callable[..., Server]) -> None:
    srv = make_server()
    mission_id = _mission(srv)
    evil = {"Origin": "http://evil.example"}
    r = srv.http.post(f"/missions/{mission_id}/cancel", json={}, headers=evil)
    assert r.status_code == 403 and "--allow-origin http://evil.example" in r.json()["detail"]
    assert srv.http.delete("/robots/amr-1", headers=evil).status_code == 403
    # the same port on another host name is another origin; so is "null" (a sandboxed frame)
    other_host = {"Origin": f"http://localhost.evil.example:{srv.settings.port}"}
    assert srv.http.post("/robots", json=ROBOT, headers=other_host).status_code == 403
    assert srv.http.post("/robots", json=ROBOT, headers={"Origin": "null"}).status_code == 403
    assert srv.http.get(f"/missions/{mission_id}").json()["status"] != "cancelled"
    assert srv.http.get("/robots", headers=evil).status_code == 200  # a read is no write


def test_the_services_own_origin_and_no_origin_pass(make_server: Callable[..., Server]) -> None:
    srv = make_server()
    own = {"Origin": srv.base}
    assert srv.http.post("/robots", json=ROBOT, headers=own).status_code == 201
    with srv.ws("/ws/telemetry", own) as ws:
        assert receive(ws, 10)["type"] == "snapshot"
    # curl and the MES send no Origin
    assert srv.http.delete("/robots/amr-1").status_code == 204
    with srv.ws("/ws/alerts") as ws:
        ws.ping().wait(10)


def test_an_allowed_origin_passes(make_server: Callable[..., Server]) -> None:
    settings = build_settings(
        allow_origins=["https://MES.fab.example:443/"],
        environ={"ONTIME_ALLOW_ORIGIN": "http://viewer.fab.example:8081"},
    )
    assert settings.allow_origins == ("https://mes.fab.example", "http://viewer.fab.example:8081")
    srv = make_server(allow_origins=settings.allow_origins)
    mes = {"Origin": "https://mes.fab.example"}
    assert srv.http.post("/robots", json=ROBOT, headers=mes).status_code == 201
    with srv.ws("/ws/telemetry", {"Origin": "http://viewer.fab.example:8081"}) as ws:
        assert receive(ws, 10)["type"] == "snapshot"
    other_port = {"Origin": "https://mes.fab.example:8443"}
    assert srv.http.delete("/robots/amr-1", headers=other_port).status_code == 403


@pytest.mark.parametrize(
    ("given", "origin"),
    [
        ("http://127.0.0.1:8000", "http://127.0.0.1:8000"),
        ("HTTP://Example.COM:80", "http://example.com"),
        ("https://example.com:443/", "https://example.com"),
        ("http://[::1]:8000", "http://[::1]:8000"),
        ("null", None),
        ("http://example.com/path", None),
        ("http://user@example.com", None),
        ("ftp://example.com", None),
        ("http://example.com:99999", None),
        ("example.com", None),
    ],
)
def test_origins_are_compared_in_one_spelling(given: str, origin: str | None) -> None:
    assert normalize_origin(given) == origin


def test_a_bad_allowed_origin_is_refused_at_start() -> None:
    with pytest.raises(SettingsError, match=r"--allow-origin 'mes\.fab\.example'"):
        build_settings(allow_origins=["mes.fab.example"], environ={})


# --- the hosts it answers to --------------------------------------------------------------------


def _as_host(srv: Server, name: str) -> dict[str, str]:
    """What a page at http://NAME:PORT sends once NAME is rebound to 127.0.0.1."""
    port = srv.settings.port
    return {"Host": f"{name}:{port}", "Origin": f"http://{name}:{port}"}


def _ws_as(srv: Server, path: str, name: str, **headers: str) -> ClientConnection:
    """A WebSocket to `ws://NAME:PORT/...` through a socket connected to the test server."""
    sock = socket.create_connection(("127.0.0.1", srv.settings.port), timeout=10)
    url = f"ws://{name}:{srv.settings.port}{path}"
    return connect(url, sock=sock, additional_headers=headers, open_timeout=10)


def test_a_dns_rebinding_page_gets_421_without_a_token(make_server: Callable[..., Server]) -> None:
    srv = make_server()
    mission_id = _mission(srv)
    evil = _as_host(srv, "evil.example")
    cancel = srv.http.post(f"/missions/{mission_id}/cancel", json={}, headers=evil)
    assert cancel.status_code == 421
    assert "--allow-host evil.example" in cancel.json()["detail"]
    assert srv.http.post("/obstacles", json={"x": 30, "y": 30}, headers=evil).status_code == 421
    assert srv.http.get("/robots", headers=evil).status_code == 421
    assert srv.http.get("/missions", headers={"Host": "evil.example"}).status_code == 421
    for path in ("/ws/telemetry", "/ws/alerts"):
        with pytest.raises(InvalidStatus) as refused:
            _ws_as(srv, path, "evil.example", Origin=evil["Origin"]).close()
        assert refused.value.response.status_code == 421
        assert b"--allow-host evil.example" in refused.value.response.body
    assert srv.http.get(f"/missions/{mission_id}").json()["status"] != "cancelled"
    assert srv.http.get("/obstacles").json() == []
    # liveness answers any name, as a probe may use one; it says nothing about missions
    assert srv.http.get("/healthz", headers=evil).status_code == 200


def test_loopback_names_and_the_allowed_hosts_pass(make_server: Callable[..., Server]) -> None:
    srv = make_server(allow_hosts=("ontime.fab.example",))
    for name in ("localhost", "127.0.0.1", "[::1]", "ontime.fab.example", "ONTIME.fab.example."):
        assert srv.http.get("/robots", headers=_as_host(srv, name)).status_code == 200, name
    fab = _as_host(srv, "ontime.fab.example")
    assert srv.http.post("/robots", json=ROBOT, headers=fab).status_code == 201
    with _ws_as(srv, "/ws/telemetry", "ontime.fab.example", Origin=fab["Origin"]) as ws:
        assert receive(ws, 10)["type"] == "snapshot"
    assert srv.http.get("/robots", headers=_as_host(srv, "other.fab.example")).status_code == 421


def test_the_allowed_hosts_come_from_the_options_and_the_environment() -> None:
    s = build_settings(
        allow_hosts=["Ontime.Fab.Example", "[::1]"],
        environ={"ONTIME_ALLOW_HOST": "viewer.fab.example, 10.0.0.5"},
    )
    assert s.allow_hosts == ("ontime.fab.example", "::1", "viewer.fab.example", "10.0.0.5")
    assert s.served_hosts >= {"127.0.0.1", "ontime.fab.example", "10.0.0.5"}
    for bad in ("http://ontime.fab.example", "ontime.fab.example:8000", "a/b"):
        with pytest.raises(SettingsError, match=r"--allow-host .* is not a host name"):
            build_settings(allow_hosts=[bad], environ={})
    public = build_settings(host="0.0.0.0", environ={"ONTIME_TOKEN": "s3cret"})
    assert "0.0.0.0" not in public.served_hosts  # a wildcard address names no host


def test_with_a_token_the_host_is_pinned_only_by_allow_host(
    make_server: Callable[..., Server],
) -> None:
    # The token guards every route: a rebinding page holds none (the cookie stays with the
    # service's real name), so any Host may carry it unless --allow-host pins the names.
    srv = make_server(token="s3cret")
    evil = _as_host(srv, "fab-server")
    assert srv.http.get("/robots", headers=evil).status_code == 401
    assert srv.http.get("/robots", headers={**evil, **WRITER}).status_code == 200
    pinned = make_server(token="s3cret", allow_hosts=("ontime.fab.example",))
    refused = pinned.http.get("/robots", headers={**_as_host(pinned, "fab-server"), **WRITER})
    assert refused.status_code == 421
    fab = _as_host(pinned, "ontime.fab.example")
    assert pinned.http.get("/robots", headers={**fab, **WRITER}).status_code == 200


# --- one door, one lock -----------------------------------------------------------------------


def test_with_a_token_every_route_but_healthz_needs_it(make_server: Callable[..., Server]) -> None:
    srv = make_server(token="s3cret")
    assert srv.http.get("/healthz").status_code == 200
    for path in ("/missions", "/missions/m-000000000000", "/robots", "/robots/amr-1",
                 "/obstacles", "/history/lateness", "/history/forecast", "/docs",
                 "/openapi.json", "/redoc", "/dashboard/", "/no/such/route"):  # fmt: skip
        r = srv.http.get(path)
        assert r.status_code == 401, path
        assert r.headers["WWW-Authenticate"] == "Bearer"
        assert "ONTIME_READ_TOKEN" in r.json()["detail"]
        assert srv.http.get(path, headers={"Authorization": "Bearer nope"}).status_code == 401
    assert srv.http.get("/missions", headers=WRITER).status_code == 200
    assert srv.http.get("/openapi.json", headers=WRITER).status_code == 200
    for path in ("/ws/telemetry", "/ws/alerts"):
        with pytest.raises(InvalidStatus) as refused:
            srv.ws(path).close()
        assert refused.value.response.status_code == 401


def test_the_read_token_reads_and_streams_but_never_writes(
    make_server: Callable[..., Server],
) -> None:
    srv = make_server(token="s3cret", read_token="look")
    assert srv.http.get("/missions", headers=READER).status_code == 200
    assert srv.http.get("/docs", headers=READER).status_code == 200
    refused = srv.http.post("/robots", json=ROBOT, headers=READER)
    assert refused.status_code == 403 and "ONTIME_TOKEN" in refused.json()["detail"]
    mission_id = _mission(srv, WRITER)
    cancel = srv.http.post(f"/missions/{mission_id}/cancel", json={}, headers=READER)
    assert cancel.status_code == 403
    assert srv.http.delete("/robots/amr-1", headers=READER).status_code == 403
    with srv.ws("/ws/telemetry", READER) as ws:
        assert receive(ws, 10)["type"] == "snapshot"


def test_a_read_token_needs_a_write_token_and_differs_from_it() -> None:
    with pytest.raises(SettingsError, match="without ONTIME_TOKEN"):
        build_settings(environ={"ONTIME_READ_TOKEN": "look"})
    with pytest.raises(SettingsError, match="equals ONTIME_TOKEN"):
        build_settings(environ={"ONTIME_READ_TOKEN": "same", "ONTIME_TOKEN": "same"})
    s = build_settings(environ={"ONTIME_READ_TOKEN": "look", "ONTIME_TOKEN": "s3cret"})
    assert s.read_token == "look" and "look" not in repr(s)


# --- the dashboard behind the door ------------------------------------------------------------


def test_viser_binds_loopback_even_with_a_public_host() -> None:
    settings = build_settings(host="0.0.0.0", environ={"ONTIME_TOKEN": "s3cret"})
    assert settings.host == "0.0.0.0" and settings.dashboard_host == "127.0.0.1"


def _listening(port: int) -> set[str]:
    """The local addresses with a socket listening on `port` (Linux's /proc/net tables)."""
    found: set[str] = set()
    for table, width in (("/proc/net/tcp", 8), ("/proc/net/tcp6", 32)):
        for line in Path(table).read_text().splitlines()[1:]:
            fields = line.split()
            address, _, hex_port = fields[1].partition(":")
            if int(hex_port, 16) == port and fields[3] == "0A":  # 0A: LISTEN
                raw = bytes.fromhex(address)
                if width == 8:
                    found.add(socket.inet_ntop(socket.AF_INET, raw[::-1]))
                else:
                    words = b"".join(raw[i : i + 4][::-1] for i in range(0, 16, 4))
                    found.add(socket.inet_ntop(socket.AF_INET6, words))
    return found


@pytest.fixture
def dashboard(make_server: Callable[..., Server]) -> Server:
    # --host 0.0.0.0 for the settings, as `ontime serve --host 0.0.0.0` would give them; the
    # test server itself listens on 127.0.0.1.
    return make_server(
        host="0.0.0.0", token="s3cret", read_token="look", dashboard=True, viser_port=free_port()
    )


def test_a_dashboard_browser_is_the_access_its_ticket_names() -> None:
    import asyncio

    from service.api.dashboard import TICKET_HEADER, DashboardActions, Tickets
    from service.door import Access

    tickets = Tickets()
    loop = asyncio.new_event_loop()
    try:
        locked = build_settings(environ={"ONTIME_TOKEN": "s3cret"})
        actions = DashboardActions(None, locked, tickets, loop)  # type: ignore[arg-type]
        with tickets.issued(Access.READ) as ticket:
            assert actions.identify({TICKET_HEADER: ticket}) is Access.READ
        assert actions.identify({TICKET_HEADER: ticket}) is Access.NONE  # spent with its link
        # viser's own loopback port, no ticket: no one while a token is set, anyone without
        assert actions.identify({}) is Access.NONE
        open_ = DashboardActions(None, build_settings(environ={}), tickets, loop)  # type: ignore[arg-type]
        assert open_.identify({}) is Access.WRITE
    finally:
        loop.close()


def _viser_port(srv: Server) -> int:
    port = srv.http.get("/healthz").json()["dashboard_port"]
    assert isinstance(port, int)
    return port


def test_viser_listens_on_loopback_only(make_server: Callable[..., Server]) -> None:
    srv = make_server(host="0.0.0.0", token="s3cret", dashboard=True, viser_port=free_port())
    assert _listening(_viser_port(srv)) == {"127.0.0.1"}


def test_the_dashboard_page_needs_the_token_and_trades_it_for_a_cookie(dashboard: Server) -> None:
    srv = dashboard
    assert srv.http.get("/dashboard/").status_code == 401
    assert srv.http.get("/dashboard/", params={"token": "nope"}).status_code == 401
    login = srv.http.get("/dashboard/", params={"token": "s3cret"})
    assert login.status_code == 200 and "refresh" in login.text
    cookie = login.headers["set-cookie"]
    assert re.search(r"HttpOnly", cookie) and re.search(r"SameSite=Strict", cookie)
    value = login.cookies[COOKIE_NAME]
    assert "s3cret" not in value
    jar = {COOKIE_NAME: value}
    page = httpx.get(f"{srv.base}/dashboard/", cookies=jar, timeout=30)
    assert page.status_code == 200 and '<div id="root">' in page.text
    assert httpx.get(f"{srv.base}/missions", cookies=jar, timeout=30).status_code == 200
    # a cookie is never a write credential, not even the write token's
    robot = httpx.post(f"{srv.base}/robots", json=ROBOT, cookies=jar, timeout=30)
    assert robot.status_code == 401
    redirect = srv.http.get("/dashboard")
    assert redirect.status_code == 307 and redirect.headers["location"] == "/dashboard/"


def test_the_dashboard_relay_refuses_a_foreign_host(make_server: Callable[..., Server]) -> None:
    import viser

    srv = make_server(dashboard=True, viser_port=free_port())
    assert srv.http.get("/dashboard/").status_code == 200
    assert srv.http.get("/dashboard/", headers=_as_host(srv, "evil.example")).status_code == 421
    protocol = f"viser-v{viser.__version__}"
    with pytest.raises(InvalidStatus) as refused:
        _ws_as(srv, "/dashboard", "evil.example", **{"Sec-WebSocket-Protocol": protocol}).close()
    assert refused.value.response.status_code == 421


def test_the_dashboards_websocket_is_relayed_behind_the_door(dashboard: Server) -> None:
    import viser
    from websockets.sync.client import connect

    srv = dashboard
    url = srv.base.replace("http", "ws", 1) + "/dashboard"
    protocol = [f"viser-v{viser.__version__}"]
    with pytest.raises(InvalidStatus) as refused:
        connect(url, subprotocols=protocol, open_timeout=10).close()  # type: ignore[arg-type]
    assert refused.value.response.status_code == 401
    login = srv.http.get("/dashboard/", params={"token": "look"})
    cookie = {"Cookie": f"{COOKIE_NAME}={login.cookies[COOKIE_NAME]}"}
    with pytest.raises(InvalidStatus) as foreign:
        connect(url, subprotocols=protocol, additional_headers={**cookie, "Origin": "http://evil.example"},  # type: ignore[arg-type]
                open_timeout=10).close()  # fmt: skip
    assert foreign.value.response.status_code == 403
    with connect(url, subprotocols=protocol, additional_headers={**cookie, "Origin": srv.base},  # type: ignore[arg-type]
                 open_timeout=10, max_size=None) as ws:  # fmt: skip
        assert ws.subprotocol == protocol[0]
        first = ws.recv(timeout=30)
        assert isinstance(first, bytes) and first  # viser's scene, msgpack
