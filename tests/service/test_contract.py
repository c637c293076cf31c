"""The contract holds: `schemathesis run` with all its checks against `ontime serve` finds
nothing, once without a token (against the committed openapi.yaml) and once with one (against
the service's own /openapi.json, which then requires the bearer token, told to schemathesis).

The run is seeded, so that every run sends the same cases; `make contract` runs it with a
larger budget (ONTIME_CONTRACT_EXAMPLES cases per operation and phase, 100 here).
"""

from __future__ import annotations

import contextlib
import os
import shlex
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path

import httpx
import pytest

from tests.service.conftest import free_port

pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parents[2]
CONFIG = Path(__file__).with_name("contract.toml")
SCHEMATHESIS = Path(sys.executable).with_name("schemathesis")
EXAMPLES = int(os.environ.get("ONTIME_CONTRACT_EXAMPLES", "100"))
SEED = int(os.environ.get("ONTIME_CONTRACT_SEED", "1"))
TOKEN = "contract-test-token-0123456789"
RUN_BOUND_S = 600  # [s] only stops a broken run from hanging the suite
START_BOUND_S = 60  # [s] the same for the server's start


@contextlib.contextmanager
def served(tmp_path: Path, env: Mapping[str, str] | None = None) -> Iterator[str]:
    """`ontime serve` as the issue runs it (one worker, --speed 10) on a free port and a
    fresh database, its output in a file (a pipe nobody reads could fill and stall it);
    its base URL. It must stop cleanly on SIGTERM."""
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    log = tmp_path / "serve.log"
    command = [
        sys.executable, "-m", "cli.main", "serve", "--port", str(port),
        "--db", str(tmp_path / "ontime.db"), "--no-dashboard", "--workers", "1",
        "--speed", "10", "--log-level", "warning",
    ]  # fmt: skip
    with log.open("w") as out:
        proc = subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT, env=env)
    try:
        deadline = time.monotonic() + START_BOUND_S
        while True:
            assert proc.poll() is None, f"ontime serve exited: {log.read_text()}"
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(base + "/readyz", timeout=1).status_code == 200:
                    break
            assert time.monotonic() < deadline, "ontime serve did not come up"
            time.sleep(0.05)  # waiting for a process to bind: there is no clock to drive
        yield base
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        try:
            code = proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
            raise AssertionError(
                f"ontime serve did not stop on SIGTERM: {log.read_text()}"
            ) from None
    assert code == 0, log.read_text()


def schemathesis_run(location: str, base_url: str, extra: Sequence[str] = ()) -> None:
    """`schemathesis run` with every check over the whole API; fails with its report."""
    command = [
        str(SCHEMATHESIS),
        "--config-file",
        str(CONFIG),
        "--no-color",
        "run",
        location,
        "--url",
        base_url,
        "--checks",
        "all",
        "--max-examples",
        str(EXAMPLES),
        "--seed",
        str(SEED),
        "--generation-database",
        "none",
        "--workers",
        "1",
        "--request-timeout",
        "30",
        *extra,
    ]
    done = subprocess.run(
        command, capture_output=True, text=True, timeout=RUN_BOUND_S, cwd=ROOT, check=False
    )
    shown = shlex.join(command).replace(TOKEN, "<token>")
    assert done.returncode == 0, f"{shown}\n{done.stdout}\n{done.stderr}"
    assert "No issues found" in done.stdout, f"{shown}\n{done.stdout}"


def test_schemathesis_finds_nothing_without_a_token(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("ONTIME_TOKEN", "ONTIME_READ_TOKEN")}
    with served(tmp_path, env) as base:
        schemathesis_run(str(ROOT / "openapi.yaml"), base)


def test_schemathesis_finds_nothing_with_a_token(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k != "ONTIME_READ_TOKEN"}
    env["ONTIME_TOKEN"] = TOKEN
    with served(tmp_path, env) as base:
        # the service's own schema, as it runs: the bearer token required everywhere but
        # the probes; schemathesis sends it, and checks that a request without it, or with
        # a wrong one, is refused
        schemathesis_run(
            f"{base}/openapi.json", base, ["--header", f"Authorization: Bearer {TOKEN}"]
        )
