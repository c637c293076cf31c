"""The service's settings: built once by a function from the CLI and the environment."""

from __future__ import annotations

import ipaddress
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

DEFAULT_MAX_BODY_BYTES = 1024 * 1024  # [B] 1 MiB, the largest request body accepted


class SettingsError(ValueError):
    """Settings that the service refuses to start with; the message says what to change."""


@dataclass(frozen=True, slots=True)
class Settings:
    """Everything the app needs to know, passed in; nothing is read at import time."""

    host: str = "127.0.0.1"
    port: int = 8000
    viser_port: int = 8080
    db_path: Path = Path("ontime.db")
    speed: float = 1.0  # sim seconds per wall second
    map_name: str = "paper"
    demo: bool = False
    telemetry_hz: float = 10.0  # [Hz] pose messages per robot, wall clock
    history_hz: float = 2.0  # [Hz] telemetry rows kept per robot, sim clock
    dashboard: bool = True
    token: str | None = field(default=None, repr=False)
    workers: int = 2  # worker processes
    checkpoint_s: float = 1.0  # [s] sim time between checkpoints of a robot
    max_body_bytes: int = DEFAULT_MAX_BODY_BYTES
    margin_recover_s: float = 0.5  # [s] hysteresis: margin that re-arms margin_negative
    bench_endpoint: bool = False  # POST /bench/parse, for `ontime bench` only
    stream_send_timeout_s: float = 10.0  # [s] a WebSocket client that takes no data is dropped


def is_loopback(host: str) -> bool:
    """Whether `host` names only this machine (localhost or a loopback address)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def build_settings(
    *,
    host: str = "127.0.0.1",
    port: int = 8000,
    viser_port: int = 8080,
    db_path: str | Path = "ontime.db",
    speed: float = 1.0,
    map_name: str = "paper",
    demo: bool = False,
    telemetry_hz: float = 10.0,
    dashboard: bool = True,
    workers: int | None = None,
    bench_endpoint: bool = False,
    environ: Mapping[str, str] | None = None,
) -> Settings:
    """Check the options and read `ONTIME_TOKEN` from `environ` (the process's by default)."""
    env = os.environ if environ is None else environ
    token = env.get("ONTIME_TOKEN") or None
    if not is_loopback(host) and token is None:
        raise SettingsError(
            f"--host {host} would expose the service beyond this machine without "
            "authentication: set ONTIME_TOKEN in the environment, or bind 127.0.0.1."
        )
    if not (speed > 0 and speed <= 1000):
        raise SettingsError(f"--speed must be in (0, 1000], got {speed}.")
    if not (telemetry_hz > 0 and telemetry_hz <= 100):
        raise SettingsError(f"--telemetry-hz must be in (0, 100], got {telemetry_hz}.")
    for name, value in (("--port", port), ("--viser-port", viser_port)):
        if not 0 <= value <= 65535:
            raise SettingsError(f"{name} must be a TCP port (0 to 65535), got {value}.")
    n_workers = workers if workers is not None else max(1, min(os.cpu_count() or 1, 8))
    if n_workers < 1:
        raise SettingsError(f"--workers must be at least 1, got {n_workers}.")
    return Settings(
        host=host,
        port=port,
        viser_port=viser_port,
        db_path=Path(db_path),
        speed=speed,
        map_name=map_name,
        demo=demo,
        telemetry_hz=telemetry_hz,
        dashboard=dashboard,
        token=token,
        workers=n_workers,
        bench_endpoint=bench_endpoint,
    )
