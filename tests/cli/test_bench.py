"""`ontime bench`'s baseline route: mounted by the bench on the real app, never by the app."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

import httpx
import pytest

from cli.benchmarks.baseline import PARSE_PATH, add_parse_route, main
from service.app import create_app
from service.settings import Settings

BODY = {"robot_id": "p0", "waypoints": [{"x": 50, "y": 50, "theta": 0, "duration_s": 60}]}


def test_the_app_has_no_bench_route(tmp_path: Path) -> None:
    app = create_app(Settings(db_path=tmp_path / "t.db", dashboard=False))
    assert PARSE_PATH not in {getattr(r, "path", None) for r in app.routes}


def test_the_baseline_route_parses_a_mission_body_like_post_missions(tmp_path: Path) -> None:
    # "test": the name the ASGI client below sends as its Host
    app = create_app(Settings(db_path=tmp_path / "t.db", dashboard=False, allow_hosts=("test",)))
    add_parse_route(app)

    async def post(body: dict[str, Any]) -> httpx.Response:
        # ASGITransport runs no lifespan: the route needs none of the services
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://test") as client:
            return await client.post(PARSE_PATH, json=body)

    done = asyncio.run(post(BODY))
    assert done.status_code == 200 and done.json() == {"waypoints": 1}
    bad = asyncio.run(post({**BODY, "waypoints": []}))
    assert bad.status_code == 422
    assert bad.json()["detail"][0]["loc"][:2] == ["body", "waypoints"]


def test_the_baseline_server_takes_the_flags_of_serve(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    assert "--no-dashboard" in capsys.readouterr().out
