"""The VDA 5050 tests' world: Debian's mosquitto on a free loopback port, virtual vehicles of
vda-5050-lib (tests/vda5050/agents.js) and the JSON schemas vda-5050-cli ships.

`make test` installs mosquitto and runs `npm ci` here; a missing broker, node or package is
an error, never a skip."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import jsonschema_rs
import paho.mqtt.client as mqtt
import pytest

from cli.benchmarks.service import stop_server, wait_up
from cli.benchmarks.vda5050 import launcher_config, vehicle_robot
from tests.service.conftest import (  # noqa: F401  (fixtures: make_server and what it needs)
    free_port,
    history_backend,
    make_server,
    pg,
    pg_url,
)

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
BOUND_S = 90.0  # [s] only stops a broken test from hanging
MOSQUITTO = Path("/usr/sbin/mosquitto")
NODE_MODULES = HERE / "node_modules"
START_BOUND_S = 30.0  # [s] only stops a broken fixture from hanging
SCHEMA_HOST = "http://vda-5050-schema.org"
TOPIC_SCHEMAS = {
    "order": "order.schema.json",
    "instantActions": "instant-actions.schema.json",
    "state": "state.schema.json",
    "visualization": "visualization.schema.json",
    "connection": "connection.schema.json",
    "factsheet": "factsheet.schema.json",
}


def _need(path: Path, what: str) -> None:
    if not path.exists():
        raise RuntimeError(f"{what} is missing at {path}: run `make vda5050` (or `make test`).")


@dataclass(frozen=True)
class Broker:
    host: str
    port: int

    @property
    def url(self) -> str:
        return f"mqtt://{self.host}:{self.port}"


def _wait_accepting(host: str, port: int, proc: subprocess.Popen[bytes]) -> None:
    deadline = time.monotonic() + START_BOUND_S
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"mosquitto exited with {proc.returncode} before accepting")
        with contextlib.suppress(OSError), socket.create_connection((host, port), timeout=0.5):
            return
        time.sleep(0.05)
    raise RuntimeError(f"mosquitto did not accept on {host}:{port} in {START_BOUND_S:g} s")


def _stop(proc: subprocess.Popen[Any]) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.fixture
def broker(tmp_path: Path) -> Iterator[Broker]:
    """A mosquitto of its own, anonymous, on a free 127.0.0.1 port; stopped after."""
    _need(MOSQUITTO, "Debian's mosquitto")
    port = free_port()
    conf = tmp_path / "mosquitto.conf"
    conf.write_text(f"listener {port} 127.0.0.1\nallow_anonymous true\npersistence false\n")
    log = (tmp_path / "mosquitto.log").open("wb")
    proc = subprocess.Popen([str(MOSQUITTO), "-c", str(conf)], stdout=log, stderr=log)
    try:
        _wait_accepting("127.0.0.1", port, proc)
        yield Broker("127.0.0.1", port)
    finally:
        _stop(proc)
        log.close()


@dataclass
class Vehicles:
    """A launcher process of virtual vehicles; `kill` and `restart` are the disturbances."""

    config_path: Path
    log_path: Path
    serials: tuple[str, ...]
    proc: subprocess.Popen[str] | None = None
    runs: list[subprocess.Popen[str]] = field(default_factory=list)
    files: list[Any] = field(default_factory=list)

    def start(self) -> None:
        _need(NODE_MODULES / "vda-5050-lib", "the npm package vda-5050-lib")
        node = shutil.which("node")
        if node is None:
            raise RuntimeError("node is not on PATH: install node 18 or later.")
        log = self.log_path.open("a")
        self.files.append(log)
        proc = subprocess.Popen(
            [node, str(HERE / "agents.js"), str(self.config_path)],
            cwd=HERE,
            stdout=subprocess.PIPE,
            stderr=log,
            text=True,
        )
        self.proc = proc
        self.runs.append(proc)
        ready: set[str] = set()
        assert proc.stdout is not None
        while ready != set(self.serials):
            line = proc.stdout.readline()
            if not line:
                raise RuntimeError(
                    f"the vehicles exited before they were ready: {self.log_path.read_text()}"
                )
            if line.startswith("ready "):
                ready.add(line.split()[1])

    def kill(self) -> None:
        """SIGKILL: no OFFLINE; the broker sends each vehicle's last will."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()

    def stop(self) -> None:
        for proc in self.runs:
            _stop(proc)
            if proc.stdout is not None:
                proc.stdout.close()
        for f in self.files:
            f.close()


@pytest.fixture
def make_vehicles(tmp_path: Path, broker: Broker) -> Iterator[Any]:
    """`make_vehicles(vehicles, **options)` starts the launcher with `vehicles` (dicts of
    serialNumber, x, y, theta, mapId) and returns its `Vehicles`; all stopped after."""
    made: list[Vehicles] = []

    def make(vehicles: list[dict[str, Any]], **options: Any) -> Vehicles:
        config = launcher_config(broker.url, vehicles, **options)
        path = tmp_path / f"vehicles-{len(made)}.json"
        path.write_text(json.dumps(config))
        v = Vehicles(
            path, tmp_path / f"vehicles-{len(made)}.log", tuple(d["serialNumber"] for d in vehicles)
        )
        made.append(v)
        v.start()
        return v

    yield make
    for v in made:
        v.stop()


class Schemas:
    """The VDA 5050 JSON schemas of one version, as vda-5050-cli exports them."""

    def __init__(self, folder: Path, version: str) -> None:
        resources = []
        self.raw: dict[str, Any] = {}
        for path in sorted(folder.glob("*.schema.json")):
            doc = json.loads(path.read_text())
            self.raw[path.name] = doc
            resources.append((doc["$id"], doc))
        registry = jsonschema_rs.Registry(resources)
        self.validators = {
            topic: jsonschema_rs.validator_for(
                self.raw[name], registry=registry, validate_formats=True
            )
            for topic, name in TOPIC_SCHEMAS.items()
            if name in self.raw
        }
        self.version = version

    def errors(self, topic: str, message: dict[str, Any]) -> list[str]:
        """Every way `message` breaks the schema of `topic` (none: it is valid)."""
        return [str(e) for e in self.validators[topic].iter_errors(message)]


@pytest.fixture(scope="session")
def schemas(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Schemas]:
    """The schemas of VDA 5050 2.0 and 2.1, exported by `vda-5050 schema -l json` at test
    time into a temporary folder (never into the repository)."""
    _need(NODE_MODULES / "vda-5050-cli", "the npm package vda-5050-cli")
    out: dict[str, Schemas] = {}
    for version in ("2.0", "2.1"):
        folder = tmp_path_factory.mktemp(f"vda5050-schemas-{version}")
        subprocess.run(
            [str(NODE_MODULES / ".bin" / "vda-5050"), "schema", "-q", "-l", "json",
             "-V", version, "-o", str(folder)],
            cwd=HERE, check=True, capture_output=True, timeout=120,
        )  # fmt: skip
        out[version] = Schemas(folder, version)
    return out


class Capture:
    """A test's own MQTT subscriber: what ontime publishes to the vehicles, and what the
    vehicles say (the messages are JSON; a payload that is not is skipped)."""

    def __init__(self, broker: Broker) -> None:
        self.messages: list[tuple[str, dict[str, Any]]] = []
        self.lock = threading.Lock()
        self.client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id="test-capture")
        self.client.on_message = self._on_message
        self.client.connect(broker.host, broker.port)
        topics = ("order", "instantActions", "visualization", "state")
        self.client.subscribe([(f"uagv/+/+/+/{t}", 1) for t in topics])
        self.client.loop_start()

    def _on_message(self, _c: object, _u: object, msg: mqtt.MQTTMessage) -> None:
        try:
            body = json.loads(msg.payload)
        except ValueError:
            return
        with self.lock:
            self.messages.append((msg.topic, body))

    def of(self, topic_end: str) -> list[tuple[str, dict[str, Any]]]:
        with self.lock:
            return [(t, m) for t, m in self.messages if t.endswith("/" + topic_end)]

    def close(self) -> None:
        self.client.loop_stop()
        self.client.disconnect()


@pytest.fixture
def capture(broker: Broker) -> Iterator[Capture]:
    c = Capture(broker)
    yield c
    c.close()


@contextlib.contextmanager
def served(tmp_path: Path, broker: Broker, map_name: str = "open") -> Iterator[httpx.Client]:
    """`ontime serve --mqtt-url` on a free port, on the map `map_name`, one worker for the
    simulated robots; stopped after."""
    port = free_port()
    log = (tmp_path / "serve.log").open("w")
    proc = subprocess.Popen(
        [
            sys.executable, "-m", "cli.main", "serve", "--port", str(port),
            "--db", str(tmp_path / "ontime.db"), "--no-dashboard", "--workers", "1",
            "--forecast-workers", "0", "--map", map_name, "--mqtt-url", broker.url,
            "--log-level", "warning",
        ],
        cwd=REPO,
        env={**os.environ, "PYTHONPATH": str(REPO)},
        stdout=log,
        stderr=subprocess.STDOUT,
    )  # fmt: skip
    base = f"http://127.0.0.1:{port}"
    http = httpx.Client(base_url=base, timeout=30)
    try:
        try:
            wait_up(base, proc, BOUND_S)
        except RuntimeError as exc:
            pytest.fail(f"{exc}: {(tmp_path / 'serve.log').read_text()}")
        yield http
    finally:
        http.close()
        stop_server(proc, 30.0)
        log.close()


@pytest.fixture
def serve(tmp_path: Path, broker: Broker) -> Iterator[httpx.Client]:
    """`served` on the open map."""
    with served(tmp_path, broker) as http:
        yield http


def add_vehicle(http: httpx.Client, serial: str = "agv-1", x: float = 0.0, y: float = 0.0) -> None:
    """`POST /robots` for the launcher's vehicle `serial` at (x, y), then until the service
    has it online with its factsheet."""
    r = http.post("/robots", json=vehicle_robot(serial, x, y))
    assert r.status_code == 201, r.text
    assert r.json()["source"] == "vda5050"

    def ready() -> bool:
        v = http.get(f"/robots/{serial}").json()["vehicle"]
        return bool(v["connection"] == "ONLINE" and v["limits_source"] == "factsheet")

    until(f"{serial} online with its factsheet", ready)


def until(what: str, probe: Any, bound_s: float = BOUND_S) -> Any:
    """Poll `probe` until it returns something true (bounded by `bound_s` [s])."""
    deadline = time.monotonic() + bound_s
    while True:
        got = probe()
        if got:
            return got
        assert time.monotonic() < deadline, f"never: {what}"
        time.sleep(0.1)


def publish(broker: Broker, messages: list[tuple[str, bytes]]) -> None:
    """Publish (topic, payload) messages in turn as someone else on the broker would, and
    wait until each is sent."""
    client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2)
    client.connect(broker.host, broker.port)
    client.loop_start()
    try:
        for topic, payload in messages:
            client.publish(topic, payload, qos=1).wait_for_publish(10)
    finally:
        client.loop_stop()
        client.disconnect()
