"""The Grafana dashboard, docs/grafana/ontime.json, against a real Prometheus scraping a real
`ontime serve --demo` (with a token, and a webhook receiver for the alert deliveries): every
panel's query is valid and returns series, and names only metrics the service exposes.

Grafana itself is not run: its dashboard model is checked as JSON, and its variables are
put in as Grafana would before the queries go to Prometheus. Prometheus is Debian's
(`make test` installs it); without it the test is skipped.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from prometheus_client.parser import text_string_to_metric_families

from tests.service.conftest import free_port
from tests.service.receiver import Receiver
from tests.service.test_e2e import ServeProcess

pytestmark = pytest.mark.e2e

PROMETHEUS = Path("/usr/bin/prometheus")
DASHBOARD = Path(__file__).resolve().parents[2] / "docs" / "grafana" / "ontime.json"
DATASOURCE = "${DS_PROMETHEUS}"
# Grafana's variables as it would put them in: a rate window of a few 1 s scrapes, the
# dashboard's range, every robot
VARIABLES = {"$__rate_interval": "15s", "$__range": "5m", "$__interval": "5s", "$robot": ".*"}
METRIC = re.compile(r"\bontime_[a-z0-9_]+\b")
TOKEN = "write-token-for-the-grafana-test"
READ_TOKEN = "read-token-for-the-grafana-test"
SECRET = "a-webhook-secret-of-32-characters"
SPEED = 10.0  # sim seconds per wall second: the demo's missions end within 20 s of wall
BOUND_S = 90  # [s] wall: a bound that stops a broken test, not a measurement


def dashboard() -> dict[str, Any]:
    model: dict[str, Any] = json.loads(DASHBOARD.read_text())
    return model


def panels(model: dict[str, Any]) -> Iterator[dict[str, Any]]:
    """Every panel, those inside a collapsed row too."""
    for panel in model["panels"]:
        yield panel
        yield from panel.get("panels", [])


def queries(model: dict[str, Any]) -> list[tuple[str, str]]:
    """(panel title, expr) of every query target, with Grafana's variables put in."""
    out = []
    for panel in panels(model):
        for target in panel.get("targets", []):
            expr = target["expr"]
            for name, value in VARIABLES.items():
                expr = expr.replace(name, value)
            assert "$" not in expr, f"{panel['title']}: a variable left in {expr}"
            out.append((panel["title"], expr))
    return out


def test_the_dashboard_is_a_grafana_model_importable_anywhere() -> None:
    model = dashboard()
    assert model["schemaVersion"] >= 36
    assert model["title"] == "ontime" and model["uid"]
    assert [i["name"] for i in model["__inputs"]] == ["DS_PROMETHEUS"]
    assert model["__inputs"][0]["pluginId"] == "prometheus"
    ids = [p["id"] for p in panels(model)]
    assert len(ids) == len(set(ids))
    for panel in panels(model):
        grid = panel["gridPos"]
        assert grid["x"] >= 0 and grid["x"] + grid["w"] <= 24, panel["title"]
        if panel["type"] == "row":
            continue
        assert panel["description"], panel["title"]
        assert panel["datasource"]["uid"] == DATASOURCE, panel["title"]
        assert panel["targets"], panel["title"]
        for target in panel["targets"]:
            assert target["datasource"]["uid"] == DATASOURCE, panel["title"]
    (robot,) = model["templating"]["list"]
    assert robot["name"] == "robot" and robot["datasource"]["uid"] == DATASOURCE
    assert robot["allValue"] == ".*"
    # no two panels overlap on the grid
    cells: dict[tuple[int, int], str] = {}
    for panel in panels(model):
        g = panel["gridPos"]
        for x in range(g["x"], g["x"] + g["w"]):
            for y in range(g["y"], g["y"] + g["h"]):
                assert (x, y) not in cells, f"{panel['title']} over {cells[(x, y)]}"
                cells[(x, y)] = panel["title"]


def listening(pid: int) -> set[tuple[str, int]]:
    """The (address, port) of every TCP socket process `pid` listens on."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            link = os.readlink(fd)
        except OSError:  # closed meanwhile
            continue
        if link.startswith("socket:["):
            inodes.add(link[8:-1])
    out = set()
    for table in ("tcp", "tcp6"):
        for line in Path(f"/proc/{pid}/net/{table}").read_text().splitlines()[1:]:
            fields = line.split()
            local, state, inode = fields[1], fields[3], fields[9]
            if state == "0A" and inode in inodes:  # LISTEN
                hex_addr, hex_port = local.split(":")
                if table == "tcp":
                    addr = ".".join(str(int(hex_addr[i : i + 2], 16)) for i in (6, 4, 2, 0))
                else:
                    addr = hex_addr
                out.add((addr, int(hex_port, 16)))
    return out


class Prometheus:
    """Prometheus on a free 127.0.0.1 port, scraping `target` every second with `token`."""

    def __init__(self, tmp_path: Path, target: str, token: str) -> None:
        self.port = free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        config = {  # JSON is YAML
            "global": {"scrape_interval": "1s", "evaluation_interval": "1s"},
            "scrape_configs": [
                {
                    "job_name": "ontime",
                    "authorization": {"credentials": token},
                    "static_configs": [{"targets": [target]}],
                }
            ],
        }
        path = tmp_path / "prometheus.yml"
        path.write_text(json.dumps(config))
        self.log = (tmp_path / "prometheus.log").open("w")
        self.proc = subprocess.Popen(
            [
                str(PROMETHEUS),
                f"--config.file={path}",
                f"--storage.tsdb.path={tmp_path / 'prometheus'}",
                f"--web.listen-address=127.0.0.1:{self.port}",
                "--log.level=warn",
            ],
            stdout=self.log,
            stderr=subprocess.STDOUT,
        )
        self.http = httpx.Client(base_url=self.base, timeout=10)
        deadline = time.monotonic() + BOUND_S
        while True:
            assert self.proc.poll() is None, (tmp_path / "prometheus.log").read_text()
            try:
                if self.http.get("/-/ready").status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            assert time.monotonic() < deadline, "Prometheus did not come up"
            time.sleep(0.1)  # waiting for a process to bind: there is no clock to drive

    def query(self, expr: str) -> list[dict[str, Any]]:
        r = self.http.get("/api/v1/query", params={"query": expr})
        assert r.status_code == 200, f"{expr}: {r.text}"
        body = r.json()
        assert body["status"] == "success", f"{expr}: {body}"
        result: list[dict[str, Any]] = body["data"]["result"]
        return result

    def query_range(self, expr: str, start: float, end: float) -> list[dict[str, Any]]:
        params = {"query": expr, "start": start, "end": end, "step": "1s"}
        r = self.http.get("/api/v1/query_range", params=params)
        assert r.status_code == 200, f"{expr}: {r.text}"
        body = r.json()
        assert body["status"] == "success", f"{expr}: {body}"
        result: list[dict[str, Any]] = body["data"]["result"]
        return result

    def value(self, expr: str) -> float:
        result = self.query(expr)
        return float(result[0]["value"][1]) if result else 0.0

    def stop(self) -> None:
        self.http.close()
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(30)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait(5)
            self.log.close()


@pytest.mark.skipif(
    not PROMETHEUS.exists(),
    reason="needs Debian's prometheus at /usr/bin/prometheus (`make test` installs it)",
)
def test_every_panel_queries_prometheus_scraping_the_demo(tmp_path: Path) -> None:
    model = dashboard()
    receiver = Receiver(SECRET).__enter__()
    env = {
        **os.environ,
        "ONTIME_TOKEN": TOKEN,
        "ONTIME_READ_TOKEN": READ_TOKEN,
        "ONTIME_ALERT_WEBHOOK_SECRET": SECRET,
    }
    serve = ServeProcess(
        tmp_path / "ontime.db",
        speed=SPEED,
        extra=["--demo", "--alert-webhook", receiver.url],
        env=env,
    )
    prometheus = None
    try:
        prometheus = Prometheus(tmp_path, f"127.0.0.1:{serve.port}", READ_TOKEN)
        began = time.time()
        for pid in (prometheus.proc.pid, serve.proc.pid):
            bound = listening(pid)
            assert bound and all(addr == "127.0.0.1" for addr, _ in bound), bound

        # until the demo has completed a mission and delivered an alert, scraped meanwhile
        deadline = time.monotonic() + BOUND_S
        while not (
            prometheus.value('sum(ontime_missions_total{outcome="completed"})') >= 1
            and prometheus.value('sum(ontime_alert_deliveries_total{result="delivered"})') >= 1
            and prometheus.value('count_over_time(up{job="ontime"}[1m])') >= 10
        ):
            assert time.monotonic() < deadline, "the demo never completed a mission"
            time.sleep(0.5)  # Prometheus scrapes on its own clock
        assert prometheus.value('min_over_time(up{job="ontime"}[1m])') == 1  # the token held

        scraped = httpx.get(
            f"{serve.base}/metrics", headers={"Authorization": f"Bearer {READ_TOKEN}"}
        )
        assert scraped.status_code == 200
        exposed = {s.name for f in text_string_to_metric_families(scraped.text) for s in f.samples}
        end = time.time()
        empty = []
        for title, expr in queries(model):
            named = set(METRIC.findall(expr))
            assert named, f"{title}: no ontime metric in {expr}"
            assert named <= exposed, f"{title}: {named - exposed} not in the scrape"
            prometheus.query(expr)  # valid now
            if not prometheus.query_range(expr, began, end):
                empty.append((title, expr))
        assert not empty, empty  # the demo, with its webhook, makes every metric
    finally:
        if prometheus is not None:
            prometheus.stop()
        serve.stop()
        receiver.stop()
