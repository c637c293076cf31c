"""/healthz and /readyz: the service, its world clock and its worker processes."""

from __future__ import annotations

from typing import Literal

from pydantic import ConfigDict, Field

from service.schemas.common import Out


class WorkerHealth(Out):
    index: int
    pid: int | None
    alive: bool
    restarts: int
    robots: list[str]
    steps: int = Field(description="control periods stepped since the worker started")
    late_steps: int = Field(description="control periods stepped more than one period late")
    send_blocked_s: float = Field(
        0.0,
        description="[s] wall time the worker spent writing its records to the API process "
        "(long when the API reads them too slowly)",
    )


class Health(Out):
    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "status": "ok",
                    "world_t_s": 1234.5,
                    "speed": 1.0,
                    "map": "paper",
                    "robots": 3,
                    "dashboard_port": 8080,
                    "workers": [
                        {
                            "index": 0,
                            "pid": 4242,
                            "alive": True,
                            "restarts": 0,
                            "robots": ["amr-1"],
                            "steps": 123400,
                            "late_steps": 3,
                            "send_blocked_s": 0.8,
                        }
                    ],
                }
            ]
        }
    )

    status: Literal["ok", "degraded"]
    world_t_s: float = Field(description="[s] world sim time since the service started")
    speed: float
    map: str
    robots: int
    dashboard_port: int | None
    workers: list[WorkerHealth]


class Readiness(Out):
    """Whether the service can take work now: the store's writer runs (its database
    answering) and every worker is up (alive and heard from since it last started), and
    the service is not stopping."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {"status": "ready", "reasons": [], "store": True, "workers_ready": 2, "workers": 2},
                {
                    "status": "not_ready",
                    "reasons": [
                        "Worker 1 was restarted and has not reported yet (its robots are being "
                        "restored from their checkpoints): ask again in a moment."
                    ],
                    "store": True,
                    "workers_ready": 1,
                    "workers": 2,
                },
            ]
        }
    )

    status: Literal["ready", "not_ready"]
    reasons: list[str] = Field(description="why it is not ready, one sentence each; empty if it is")
    store: bool = Field(description="the history's writer thread runs and its database answers")
    workers_ready: int = Field(description="worker processes up and running their robots")
    workers: int = Field(description="worker processes the service runs")
