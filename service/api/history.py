"""/history and /alerts: what the database remembers."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Query, Request

from service.api.deps import FleetDep, single_query_values
from service.api.responses import INVALID, merge, problem
from service.api.tables import LATENESS_COLUMNS, csv_doc, csv_response, lateness_rows, wants_csv
from service.errors import Invalid, NotFound, field_error
from service.fleet.calibration import forecast_report
from service.schemas import (
    TIME_MAX,
    TIME_MIN,
    AlertPage,
    AlertType,
    ApiTime,
    ForecastCalibration,
    LatenessReport,
    ObstacleModelPublic,
)
from service.store import missions as missions_db

WINDOW_TIME = (
    f"ISO 8601; UTC if no offset; from year {TIME_MIN.year} up to {TIME_MAX.year - 1} as written"
)

router = APIRouter(tags=["history"], dependencies=[Depends(single_query_values)])


@router.get(
    "/history/lateness",
    summary="Lateness by robot, by cause and by map zone; on time, late, mean / p95 / max",
    description=(
        "Over missions that ended in [since, until). Lateness statistics are over completed "
        "missions; a mission is on time when it ends at most 0.1 s late. Each completed "
        "mission's lateness is split by cause (obstacle:<id>, queue:<mission id>, start, "
        "unknown; the shares sum to it), and each cause lies in a map zone, the fixture "
        "nearest to where it happened. With `Accept: text/csv`, one row per robot, cause "
        "and zone (`group` says which)."
    ),
    operation_id="history_lateness",
    responses=merge(
        csv_doc(",".join(LATENESS_COLUMNS) + "\nrobot,amr-1,4,4,2,2,6.9,19.1,19.8,27.6,30.3\n"),
        INVALID,
    ),
)
async def history_lateness(
    fleet: FleetDep,
    request: Request,
    robot_id: Annotated[str | None, Query(max_length=64, examples=["amr-1"])] = None,
    since: Annotated[ApiTime | None, Query(description=WINDOW_TIME)] = None,
    until: Annotated[ApiTime | None, Query(description=WINDOW_TIME)] = None,
) -> LatenessReport:
    report = await fleet.lateness_report(robot_id, since, until)
    if wants_csv(request):
        return csv_response(LATENESS_COLUMNS, lateness_rows(report))  # type: ignore[return-value]
    return report


@router.get(
    "/history/forecast",
    summary="How well the forecasts came true: Brier skill, reliability, p90 coverage",
    description=(
        "Over the missions that ended in [since, until) (of `robot_id`, or all), the "
        "forecast each got at submit (the one of its 201) and the one made from its real "
        "start, against how it ended: late when it ended more than 0.1 s after its "
        "deadline. Only completed missions are judged; cancelled, failed and interrupted "
        "ones are counted in `not_judged` and left out. Per forecast: how many were judged, "
        "the share late, the mean forecast P(late), the Brier score, the Brier score of the "
        "window's own share late (climatology) and the skill over it, the share of "
        "latenesses within the forecast's p90, and 10 reliability bins of P(late)."
    ),
    operation_id="history_forecast",
    responses=merge(
        problem(
            404,
            "No robot has this id, nor has any mission of one in the history.",
            "There is no robot 'amr-9', nor any mission of one in the history: check the id "
            "(GET /robots lists the robots).",
        ),
        INVALID,
    ),
)
async def history_forecast(
    fleet: FleetDep,
    robot_id: Annotated[str | None, Query(max_length=64, examples=["amr-1"])] = None,
    since: Annotated[ApiTime | None, Query(description="ended at or after; " + WINDOW_TIME)] = None,
    until: Annotated[ApiTime | None, Query(description="ended before; " + WINDOW_TIME)] = None,
) -> ForecastCalibration:
    if since is not None and until is not None and until <= since:
        raise Invalid(
            [
                field_error(
                    ("query", "until"),
                    f"until ({until.isoformat()}) must be later than since "
                    f"({since.isoformat()}): the window [since, until) would hold no mission.",
                    until.isoformat(),
                )
            ]
        )
    if robot_id is not None and robot_id not in fleet.robots:
        rid = robot_id
        if not await fleet.store.call(lambda conn: missions_db.robot_has_missions(conn, rid)):
            raise NotFound(
                f"There is no robot {robot_id!r}, nor any mission of one in the history: "
                "check the id (GET /robots lists the robots)."
            )
    return await forecast_report(fleet.store, robot_id, since, until)


@router.get(
    "/history/obstacles",
    summary="The fab's obstacle model per map zone, learned from the completed missions",
    description=(
        "Zones are square cells of `zone_m` metres from the map's lower-left corner, row "
        "by row from the bottom. Per zone: the metres of exposure there (the completed "
        "missions' travel where an obstacle could have been met) and the obstacles their "
        "lasers saw there, each once (robots aside), the rate of obstacles per metre of "
        "exposure and the blocking-time quantiles from a hierarchical (empirical Bayes) "
        "model: the zone's own history, its neighbours' and the fab's fitted population, "
        "anchored on the paper's scenarios (blocking times from the waits and, as lower "
        "bounds, the bypasses), and the history's weight; `enough` once the zone's own "
        "history weighs `enough_weight` of its estimate (shown only: nothing switches on "
        "it). A zone with no history shows what its neighbours and the fab say. The "
        "forecast of every mission draws from this model; it moves each time a mission "
        "completes."
    ),
    operation_id="history_obstacles",
    responses=INVALID,
)
async def history_obstacles(
    fleet: FleetDep,
    with_history: Annotated[
        bool, Query(description="only the zones with any history (metres or obstacles)")
    ] = False,
) -> ObstacleModelPublic:
    return fleet.obstacle_model(with_history)


@router.get(
    "/alerts",
    summary="The alerts sent on /ws/alerts, oldest first, filtered and paged",
    operation_id="list_alerts",
    responses=INVALID,
)
async def list_alerts(
    fleet: FleetDep,
    since: Annotated[ApiTime | None, Query(description="sent at or after; " + WINDOW_TIME)] = None,
    until: Annotated[ApiTime | None, Query(description="sent before; " + WINDOW_TIME)] = None,
    type: Annotated[AlertType | None, Query()] = None,
    robot_id: Annotated[str | None, Query(max_length=64, examples=["amr-1"])] = None,
    mission_id: Annotated[str | None, Query(max_length=64)] = None,
    after_id: Annotated[
        int | None, Query(ge=0, le=2**63 - 1, description="`next_after_id` of the previous page")
    ] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 200,
) -> AlertPage:
    return await fleet.alerts_page(since, until, type, robot_id, mission_id, after_id, limit)
