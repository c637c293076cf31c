"""A bounded schemathesis run over openapi.yaml against a real server: no 5xx."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
import schemathesis
from hypothesis import HealthCheck, settings

from service.settings import Settings
from tests.service.conftest import REAL_SIM, ThreadedServer, free_port

ROOT = Path(__file__).resolve().parents[2]
schema = schemathesis.openapi.from_path(str(ROOT / "openapi.yaml"))


@pytest.fixture(scope="module")
def base_url(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    db = tmp_path_factory.mktemp("fuzz") / "ontime.db"
    s = Settings(db_path=db, port=free_port(), dashboard=False, workers=1, speed=10.0)
    with ThreadedServer(s, REAL_SIM):
        yield f"http://127.0.0.1:{s.port}"


@schema.parametrize()
@settings(
    max_examples=25,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
def test_no_server_errors(case: schemathesis.Case, base_url: str) -> None:
    response = case.call(base_url=base_url, timeout=30)
    assert response.status_code < 500, f"{case.method} {case.formatted_path}: {response.text}"
