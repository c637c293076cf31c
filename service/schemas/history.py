"""/history: lateness over the missions that ended in a window."""

from __future__ import annotations

from pydantic import ConfigDict, Field

from service.schemas.common import Out


class RobotLateness(Out):
    robot_id: str
    missions: int = Field(description="missions that ended in the window")
    completed: int
    on_time: int
    late: int
    mean_lateness_s: float | None
    p95_lateness_s: float | None
    max_lateness_s: float | None
    delay_by_cause_s: dict[str, float] = Field(
        description="[s] total delay caused by obstacles, by the action taken (bypass, wait)"
    )


class LatenessReport(Out):
    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "since": None,
                    "until": None,
                    "robots": [
                        {
                            "robot_id": "amr-1",
                            "missions": 4,
                            "completed": 4,
                            "on_time": 2,
                            "late": 2,
                            "mean_lateness_s": 6.9,
                            "p95_lateness_s": 19.1,
                            "max_lateness_s": 19.8,
                            "delay_by_cause_s": {"bypass": 9.3, "wait": 21.0},
                        }
                    ],
                }
            ]
        }
    )

    since: str | None
    until: str | None
    robots: list[RobotLateness]
