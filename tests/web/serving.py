"""A real `ontime serve` in a child process, on free 127.0.0.1 ports, for the browser tests."""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx

START_TIMEOUT_S = 60.0  # [s] wall: a bound on the start, never a measurement


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


@dataclass(frozen=True)
class Served:
    api: str  # http://127.0.0.1:<port>
    viser_port: int  # viser's own port, on loopback; the browser goes through /dashboard/

    @property
    def dashboard(self) -> str:
        return f"{self.api}/dashboard/"


@contextlib.contextmanager
def serve(tmp: Path, *args: str, environ: Mapping[str, str] | None = None) -> Iterator[Served]:
    """`ontime serve ARGS` with the ONTIME_* variables of `environ` only; stopped after."""
    api_port, viser_port = free_port(), free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("ONTIME_")}
    env.update(environ or {})
    log_path = tmp / "serve.log"
    with log_path.open("w") as log:
        proc = subprocess.Popen(
            [sys.executable, "-m", "cli.main", "serve", *args,
             "--host", "127.0.0.1", "--port", str(api_port), "--viser-port", str(viser_port),
             "--db", str(tmp / "ontime.db")],
            stdout=log, stderr=subprocess.STDOUT, env=env,
        )  # fmt: skip
        api = f"http://127.0.0.1:{api_port}"
        try:
            deadline = time.monotonic() + START_TIMEOUT_S
            while True:  # the service is another process: its readiness can only be polled
                assert proc.poll() is None, log_path.read_text()
                try:
                    health = httpx.get(f"{api}/healthz", timeout=1.0)
                    if health.status_code == 200:
                        break
                except httpx.TransportError:
                    pass
                assert time.monotonic() < deadline, "ontime serve did not answer /healthz"
                time.sleep(0.2)
            # viser moves on when its port is taken: the service reports the one it bound.
            port = health.json()["dashboard_port"]
            assert port, health.text
            yield Served(api, int(port))
        finally:
            proc.terminate()
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def close_software_gl_notice(page: Any, timeout_ms: float) -> None:
    """viser warns that WebGL runs in software (it does, here): close it so it hides nothing.
    On a loaded machine the page can take long to settle enough for the click: force it, as
    Playwright's "stable" check wants two equal animation frames, which a page drawing WebGL
    in software may not paint within the timeout."""
    notice = page.locator(".mantine-Notification-root", has_text="Software WebGL")
    notice.first.wait_for(timeout=timeout_ms)
    notice.first.locator("button").click(force=True, timeout=timeout_ms)
    notice.first.wait_for(state="detached", timeout=timeout_ms)
