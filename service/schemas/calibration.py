"""/history/forecast: how well the forecasts of the missions that ended in a window matched
what happened, at submit and at start."""

from __future__ import annotations

from pydantic import ConfigDict, Field

from service.jsontypes import JSONObject, JSONValue
from service.schemas.common import Out


def _bins_example(rows: list[tuple[int, float | None, float | None]]) -> list[JSONValue]:
    return [
        {
            "p_low": k / 10,
            "p_high": (k + 1) / 10,
            "n": n,
            "mean_p_late": mean,
            "late_share": late,
        }
        for k, (n, mean, late) in enumerate(rows)
    ]


CALIBRATION_EXAMPLE: JSONObject = {
    "since": "2025-01-01T00:00:00.000Z",
    "until": None,
    "ended": 212,
    "completed": 200,
    "not_judged": {"cancelled": 9, "failed": 1, "interrupted": 2},
    "at_submit": {
        "n": 200,
        "without_forecast": 0,
        "late_share": 0.33,
        "mean_p_late": 0.3125,
        "brier": 0.1702,
        "brier_climatology": 0.2211,
        "brier_skill": 0.2302,
        "p90_coverage": 0.885,
        "bins": _bins_example(
            [
                (71, 0.0312, 0.0563),
                (22, 0.1493, 0.1818),
                (19, 0.2511, 0.2632),
                (17, 0.3488, 0.4118),
                (16, 0.4431, 0.375),
                (14, 0.5502, 0.5714),
                (13, 0.6478, 0.6923),
                (11, 0.7467, 0.7273),
                (9, 0.8519, 0.8889),
                (8, 0.9625, 1.0),
            ]
        ),
    },
    "at_start": {
        "n": 198,
        "without_forecast": 2,
        "late_share": 0.3283,
        "mean_p_late": 0.3191,
        "brier": 0.1498,
        "brier_climatology": 0.2205,
        "brier_skill": 0.3206,
        "p90_coverage": 0.8939,
        "bins": _bins_example(
            [
                (80, 0.0207, 0.025),
                (15, 0.1487, 0.1333),
                (14, 0.2514, 0.2857),
                (13, 0.3492, 0.3846),
                (12, 0.4475, 0.5),
                (12, 0.5518, 0.5),
                (13, 0.6462, 0.6154),
                (12, 0.7508, 0.8333),
                (13, 0.8462, 0.8462),
                (14, 0.9643, 1.0),
            ]
        ),
    },
}


class ReliabilityBin(Out):
    p_low: float = Field(description="the bin's lowest forecast P(late) (included)")
    p_high: float = Field(description="its highest (excluded; 1 is in the last bin)")
    n: int = Field(description="judged missions whose forecast P(late) fell in the bin")
    mean_p_late: float | None = Field(description="their mean forecast P(late); null when n is 0")
    late_share: float | None = Field(
        description="the share of them that ended late; null when n is 0"
    )


class CalibrationPublic(Out):
    """The forecasts made at one moment of the missions' lives, judged on their outcomes."""

    n: int = Field(description="completed missions of the window with this forecast: judged")
    without_forecast: int = Field(
        description=(
            "completed missions of the window without it (stored before the service kept "
            "forecasts, or the service stopped before it was made)"
        )
    )
    late_share: float | None = Field(
        description="the share of the judged missions that ended more than 0.1 s late"
    )
    mean_p_late: float | None = Field(description="their mean forecast P(late)")
    brier: float | None = Field(
        description="mean of (P(late) - late)^2 over them, late 1 or 0: 0 is perfect"
    )
    brier_climatology: float | None = Field(
        description=(
            "the Brier score of forecasting every mission at the window's own share late: "
            "late_share * (1 - late_share)"
        )
    )
    brier_skill: float | None = Field(
        description=(
            "1 - brier / brier_climatology: 1 perfect, 0 no better than the share late, "
            "negative worse; null when brier_climatology is 0 (every judged mission on time, "
            "or every one late: no forecast can beat the base rate, and brier says how near "
            "it came) or when nothing was judged"
        )
    )
    p90_coverage: float | None = Field(
        description=(
            "the share of the judged missions whose lateness was at or below the forecast's "
            "lateness_p90_s (a mission on time, 0.1 s late or less, is within any p90); "
            "0.9 when the tail is right"
        )
    )
    bins: list[ReliabilityBin] = Field(
        description="10 bins of forecast P(late), [0, 0.1) to [0.9, 1], each with its count"
    )


class ForecastCalibration(Out):
    model_config = ConfigDict(json_schema_extra={"examples": [CALIBRATION_EXAMPLE]})

    since: str | None
    until: str | None
    ended: int = Field(description="missions that ended in [since, until)")
    completed: int = Field(description="of them, completed: the ones whose outcome is judged")
    not_judged: dict[str, int] = Field(
        description=(
            "the others, by status (cancelled, failed, interrupted): a mission that did not "
            "complete has no lateness to judge its forecast by, and is left out"
        )
    )
    at_submit: CalibrationPublic = Field(
        description="the forecast of the 201 (from the predicted start, behind the queue)"
    )
    at_start: CalibrationPublic = Field(
        description=(
            "the forecast made from the mission's real start, when its robot began it, with "
            "the obstacle model of that moment"
        )
    )
