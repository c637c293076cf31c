"""The forecast of a mission, the dispatch that chose its robot, and the fab's obstacle model."""

from __future__ import annotations

from pydantic import ConfigDict, Field

from service.jsontypes import JSONObject
from service.schemas.common import Out

FORECAST_EXAMPLE: JSONObject = {
    "p_late": 0.12,
    "lateness_p50_s": 0.0,
    "lateness_p90_s": 4.8,
    "samples": 1000,
}


class ForecastPublic(Out):
    """How likely the mission is to be late: Monte Carlo over the obstacles the fab's model
    (GET /history/obstacles) draws along what remains of its route, each met with the
    navigator's own decision for that place (bypass or wait) and recovered at the max
    limits; behind the draws of the missions ahead of it on its robot."""

    model_config = ConfigDict(json_schema_extra={"examples": [FORECAST_EXAMPLE]})

    p_late: float = Field(
        description="share of the draws that end more than 0.1 s after the deadline"
    )
    lateness_p50_s: float = Field(description="[s] median lateness over the draws (0: on time)")
    lateness_p90_s: float = Field(description="[s] 90th percentile of the lateness")
    samples: int = Field(description="how many draws")


class DispatchCandidate(Out):
    robot_id: str
    feasible: bool
    predicted_lateness_s: float | None = Field(
        description="[s] the schedule's deterministic prediction on this robot; null if infeasible"
    )
    p_late: float | None = Field(description="the forecast's P(late) on this robot")
    predicted_start_at: str | None = Field(
        description="ISO 8601: when it would start there (where the robot's queue ends)"
    )
    note: str = Field(description="why it cannot take the mission, or how it compares")


class DispatchPublic(Out):
    """Which robot took a mission posted without `robot_id`, and why."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "robot_id": "amr-2",
                    "reason": "lowest predicted lateness (0.00 s), then lowest P(late) (0.03 "
                    "against 0.41 for amr-1)",
                    "candidates": [
                        {
                            "robot_id": "amr-1",
                            "feasible": True,
                            "predicted_lateness_s": 0.0,
                            "p_late": 0.41,
                            "predicted_start_at": "2025-01-02T03:04:05.000Z",
                            "note": "P(late) 0.41",
                        },
                        {
                            "robot_id": "amr-2",
                            "feasible": True,
                            "predicted_lateness_s": 0.0,
                            "p_late": 0.03,
                            "predicted_start_at": "2025-01-02T03:04:05.000Z",
                            "note": "chosen",
                        },
                    ],
                }
            ]
        }
    )

    robot_id: str = Field(description="the robot chosen")
    reason: str = Field(description="why this one, in words")
    candidates: list[DispatchCandidate] = Field(
        description=(
            "every robot considered, by id: feasible ones by predicted lateness, then P(late), "
            "then predicted start, then id"
        )
    )


class PriorPublic(Out):
    """What a zone without history is believed to be like: the population fitted to every
    zone's history (empirical Bayes), anchored on the paper's scenarios."""

    rate_per_m: float = Field(description="[1/m] population mean: obstacles per metre of exposure")
    metres: float = Field(
        description=(
            "[m] how much exposure a zone's prior rate is worth (fitted to the zones' spread)"
        )
    )
    neighbour_metres: float | None = Field(
        default=None,
        description=(
            "[m] how much exposure the population mean is worth against the neighbouring "
            "zones' history in a zone's prior rate (null: the neighbours do not move it)"
        ),
    )
    blocking_median_s: float = Field(
        description="[s] the fab's blocking time (every zone's waits and the paper's): median"
    )
    blocking_sigma: float = Field(description="its log standard deviation")
    weight: float = Field(
        description=(
            "how many observed waits the fab's blocking time is worth in a zone's "
            "(fitted to the zones' spread)"
        )
    )


class ZonePublic(Out):
    id: str = Field(description="z<col>-<row>: column from the left, row from the bottom")
    x0: float = Field(description="[m] lower-left corner")
    y0: float
    x1: float = Field(description="[m] upper-right corner")
    y1: float
    metres: float = Field(
        description=(
            "[m] exposure there: the completed missions' travel where an obstacle could "
            "have been met"
        )
    )
    obstacles: int = Field(
        description="obstacles met there, one by one (robots aside): a cluster is several"
    )
    waits: int = Field(description="of them, waits whose blocking time was observed")
    rate_per_m: float = Field(description="[1/m] obstacles per metre, prior and history")
    blocking_p50_s: float = Field(description="[s] median blocking time, prior and history")
    blocking_p90_s: float = Field(description="[s] 90th percentile of the blocking time")
    history_weight: float = Field(
        description="the history's share of the model, 0 to 1: the lower of rate and blocking"
    )
    enough: bool = Field(
        description=(
            "the zone's own history outweighs its prior (history_weight >= enough_weight); "
            "shown only: the model blends prior and history smoothly"
        )
    )


class ObstacleModelPublic(Out):
    map: str
    zone_m: float = Field(
        description="[m] side of a zone (square cells from the map's lower-left corner)"
    )
    prior: PriorPublic
    enough_weight: float
    zones: list[ZonePublic] = Field(description="row by row, from the bottom")
