"""/history and /alerts: lateness over the missions that ended in a window, by robot, cause
and zone; a mission's stored samples; the alerts sent."""

from __future__ import annotations

from typing import Literal

from pydantic import ConfigDict, Field

from service.schemas.common import AlertType, Mode, Out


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
    lateness_by_kind_s: dict[str, float] = Field(
        description=(
            "[s] the completed missions' lateness by kind of cause (obstacle, robot, queue, "
            "start, unknown); it sums to their lateness. Each cause by name: GET "
            "/history/lateness/causes?robot_id="
        )
    )


CauseKind = Literal["obstacle", "robot", "queue", "start", "unknown"]
"""A cause's kind: its name up to the first colon (`obstacle:<id>`), or all of it."""


class CauseLateness(Out):
    cause: str = Field(
        description="obstacle:<id>, robot:<id>, queue:<mission id>, start or unknown"
    )
    missions: int = Field(description="completed missions it delayed or made late")
    lateness_share_s: float = Field(description="[s] its share of their lateness, in all")
    delay_s: float = Field(description="[s] the delay it caused, absorbed or not")


class OtherCauses(Out):
    """The causes not listed in `by_cause`, summed: with them the shares sum to the
    window's lateness."""

    causes: int = Field(description="how many distinct causes are not listed")
    missions: int = Field(description="their entries summed (a completed mission each)")
    lateness_share_s: float = Field(description="[s] their shares of the lateness, summed")
    delay_s: float = Field(description="[s] their delays, summed")


class CausePage(Out):
    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "causes": [
                        {
                            "cause": "obstacle:m-3f2a9c1b7d40-d1",
                            "missions": 1,
                            "lateness_share_s": 19.8,
                            "delay_s": 46.3,
                        }
                    ],
                    "total": 1,
                    "next_after": None,
                }
            ]
        }
    )

    causes: list[CauseLateness] = Field(description="largest share first, then by name")
    total: int = Field(description="distinct causes in the window (of the kind asked for)")
    next_after: str | None = Field(
        description="pass as `after` for the next page; null on the last page"
    )


class ZoneLateness(Out):
    zone: str | None = Field(
        description="the fixture nearest to where the delays happened (null: a map without)"
    )
    missions: int
    lateness_share_s: float
    delay_s: float
    causes: dict[str, float] = Field(description="[s] lateness share by kind of cause")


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
                            "lateness_by_kind_s": {"obstacle": 19.8, "queue": 7.8},
                        }
                    ],
                    "by_cause": [
                        {
                            "cause": "obstacle:m-3f2a9c1b7d40-d1",
                            "missions": 1,
                            "lateness_share_s": 19.8,
                            "delay_s": 46.3,
                        }
                    ],
                    "other_causes": {
                        "causes": 1,
                        "missions": 1,
                        "lateness_share_s": 7.8,
                        "delay_s": 7.8,
                    },
                    "by_zone": [
                        {
                            "zone": "CVD cluster C2",
                            "missions": 1,
                            "lateness_share_s": 19.8,
                            "delay_s": 46.3,
                            "causes": {"obstacle": 19.8},
                        }
                    ],
                }
            ]
        }
    )

    since: str | None
    until: str | None
    robots: list[RobotLateness]
    by_cause: list[CauseLateness] = Field(
        description="the `causes` largest shares, largest first (then by name); the rest "
        "in `other_causes`, all of them paged by GET /history/lateness/causes"
    )
    other_causes: OtherCauses
    by_zone: list[ZoneLateness] = Field(
        description="every zone (a map's fixtures: a few dozen), largest share first"
    )


class TraceSample(Out):
    t_s: float | None = Field(description="[s] since the mission started")
    time: str
    x: float = Field(description="[m] estimated")
    y: float
    theta: float
    speed_mps: float
    v_ref_mps: float | None = Field(description="[m/s] the reference speed (Fig. 5)")
    margin_s: float | None = Field(description="[s] the margin (Fig. 7)")
    lateness_s: float | None
    mode: str
    leg: int | None


class MissionTrace(Out):
    mission_id: str
    samples: list[TraceSample] = Field(
        description="in time order, at the history rate (2 Hz of sim time) and at every event"
    )


DeliveryState = Literal["pending", "delivered", "given_up"]
"""As the API spells it; the lifecycle is `service.webhooks.state.DeliveryState`."""


class AlertDeliveryPublic(Out):
    """The alert's delivery to one webhook (`ontime serve --alert-webhook`)."""

    id: str = Field(
        description="the delivery's id, sent as X-Ontime-Delivery on every attempt (a "
        "receiver takes each id once)"
    )
    webhook: int | None = Field(
        description="the webhook's number, from 0, in the order configured (the "
        "--alert-webhook flags, then the --alert-webhook-config file's); null when it is no "
        "longer configured"
    )
    host: str = Field(description="the webhook's host, and its port when the URL names one")
    state: DeliveryState = Field(
        description="pending: not delivered yet (it is being sent, waits for the robot's "
        "earlier alerts, or for its retry); delivered: the receiver answered 2xx; given_up: "
        "not delivered within the history's retention, or its webhook is no longer configured"
    )
    attempts: int = Field(description="attempts made so far")
    last_error: str | None = Field(
        description="what went wrong in the last failed attempt (no answer in time, a refused "
        "connection, an HTTP status other than 2xx)"
    )
    last_attempt_at: str | None = Field(
        description="when the last attempt ended (its answer came, or its time ran out)"
    )
    delivered_at: str | None = Field(description="when the receiver answered 2xx")
    given_up_reason: str | None = Field(description="why it was given up (given_up only)")


class AlertPublic(Out):
    id: int = Field(description="grows with every alert: pass the last as after_id")
    type: AlertType
    robot_id: str
    mission_id: str | None
    t_s: float | None
    time: str
    margin_s: float | None
    predicted_lateness_s: float | None
    message: str
    waiting_for: str | None = Field(
        None,
        description="robot_stuck: the robot it yields to or whose footprint stopped it; "
        "null when nothing is known (and in the other alerts)",
    )
    mode: Mode | None = Field(None, description="robot_stuck: the robot's mode while it stands")
    still_s: float | None = Field(
        None, description="[s] robot_stuck: world time the robot has stood still"
    )
    x: float | None = Field(None, description="[m] robot_stuck: its true position, world frame")
    y: float | None = Field(None, description="[m] robot_stuck")
    deliveries: list[AlertDeliveryPublic] = Field(
        default_factory=list,
        description="its delivery to each alert webhook configured when it was raised (none "
        "without webhooks)",
    )


class AlertPage(Out):
    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "alerts": [
                        {
                            "id": 41,
                            "type": "mission_predicted_late",
                            "robot_id": "amr-1",
                            "mission_id": "m-7c1e0b2a9f33",
                            "t_s": None,
                            "time": "2025-01-02T03:06:12.400Z",
                            "margin_s": -3.2,
                            "predicted_lateness_s": 3.2,
                            "message": "Mission m-7c1e0b2a9f33 on robot amr-1 is predicted "
                            "3.2 s late before it starts (margin -3.2 s): it starts after "
                            "mission m-3f2a9c1b7d40 on the same robot, which is predicted "
                            "8.2 s late because of obstacle m-3f2a9c1b7d40-d1.",
                            "deliveries": [
                                {
                                    "id": "6f1c2e0a-93b4-4d7e-8a51-0c2b9d4e7f13",
                                    "webhook": 0,
                                    "host": "mes.fab.example",
                                    "state": "delivered",
                                    "attempts": 1,
                                    "last_error": None,
                                    "last_attempt_at": "2025-01-02T03:06:12.431Z",
                                    "delivered_at": "2025-01-02T03:06:12.431Z",
                                    "given_up_reason": None,
                                }
                            ],
                        },
                        {
                            "id": 42,
                            "type": "robot_stuck",
                            "robot_id": "amr-2",
                            "mission_id": "m-5d0e8a71c2b9",
                            "t_s": 131.5,
                            "time": "2025-01-02T03:06:14.900Z",
                            "margin_s": -12.4,
                            "predicted_lateness_s": 12.4,
                            "message": "Robot amr-2 has stood still for 60.1 s on mission "
                            "m-5d0e8a71c2b9, waiting for robot amr-4 (mode yielding).",
                            "waiting_for": "amr-4",
                            "mode": "yielding",
                            "still_s": 60.1,
                            "x": 50.001,
                            "y": 52.27,
                            "deliveries": [
                                {
                                    "id": "0b7d3a52-1e64-4c8f-9f2a-5d8e6c1b4a90",
                                    "webhook": 0,
                                    "host": "mes.fab.example",
                                    "state": "pending",
                                    "attempts": 3,
                                    "last_error": "No answer within 10 s.",
                                    "last_attempt_at": "2025-01-02T03:06:31.120Z",
                                    "delivered_at": None,
                                    "given_up_reason": None,
                                }
                            ],
                        },
                    ],
                    "next_after_id": None,
                }
            ]
        }
    )

    alerts: list[AlertPublic]
    next_after_id: int | None = Field(description="pass as after_id for the next page")
