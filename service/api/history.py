"""/history and /alerts: what the database remembers."""

from __future__ import annotations

import base64
import binascii
import json
import math
from datetime import datetime
from typing import Annotated

from fastapi import APIRouter, Depends, Query, Request

from service.api.deps import FleetDep, single_query_values
from service.api.responses import INVALID, merge, problem
from service.api.tables import LATENESS_COLUMNS, csv_doc, csv_response, lateness_rows, wants_csv
from service.errors import Invalid, NotFound, field_error
from service.fleet import reports
from service.fleet.calibration import forecast_report
from service.schemas import (
    TIME_MAX,
    TIME_MIN,
    AlertPage,
    AlertType,
    ApiTime,
    CauseKind,
    CausePage,
    ForecastCalibration,
    LatenessReport,
    ObstacleModelPublic,
)
from service.store import history
from service.store import missions as missions_db
from service.store.causes import CauseKey
from service.util import unix_of

WINDOW_TIME = (
    f"ISO 8601; UTC if no offset; from year {TIME_MIN.year} up to {TIME_MAX.year - 1} as written"
)


# a robot id that names no robot, now or in the history
UNKNOWN_IN_HISTORY = problem(
    404,
    "No robot has this id, nor has any mission of one in the history.",
    "There is no robot 'amr-9', nor any mission of one in the history: check the id "
    "(GET /robots lists the robots).",
)

router = APIRouter(tags=["history"], dependencies=[Depends(single_query_values)])

TOP_CAUSES_MAX = 1000  # causes the report lists by name at most; the paged list has them all
CAUSE_PAGE_MAX = 1000  # causes per page at most
CURSOR_CHARS_MAX = 400  # an `after` cursor's length at most (a share and a cause id)


@router.get(
    "/history/lateness",
    summary="Lateness by robot, by cause and by map zone; on time, late, mean / p95 / max",
    description=(
        "Over missions that ended in [since, until). Lateness statistics are over completed "
        "missions; a mission is on time when it ends at most 0.1 s late. Each completed "
        "mission's lateness is split by cause (obstacle:<id>, queue:<mission id>, start, "
        "unknown; the shares sum to it), and each cause lies in a map zone, the fixture "
        "nearest to where it happened. An obstacle's id is new for each disturbance, so the "
        "causes can be as many as the missions: the report lists the `causes` largest "
        "shares by name (largest first, then by name) and sums the rest in `other_causes`, "
        "so that the shares still sum to the lateness; GET /history/lateness/causes pages "
        "through all of them. Each robot's lateness is split by kind of cause (obstacle, "
        "robot, queue, start, unknown), each zone's too. With `Accept: text/csv`, one row "
        "per robot, listed cause and zone (`group` says which) and one `other_causes` row."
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
    causes: Annotated[
        int,
        Query(
            ge=0,
            le=TOP_CAUSES_MAX,
            description="how many causes `by_cause` lists by name, the largest shares",
        ),
    ] = reports.TOP_CAUSES,
) -> LatenessReport:
    report = await fleet.history.lateness_report(robot_id, since, until, causes)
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
        UNKNOWN_IN_HISTORY,
        INVALID,
    ),
)
async def history_forecast(
    fleet: FleetDep,
    robot_id: Annotated[str | None, Query(max_length=64, examples=["amr-1"])] = None,
    since: Annotated[ApiTime | None, Query(description="ended at or after; " + WINDOW_TIME)] = None,
    until: Annotated[ApiTime | None, Query(description="ended before; " + WINDOW_TIME)] = None,
) -> ForecastCalibration:
    _check_window(since, until)
    await _check_robot(fleet, robot_id)
    return await forecast_report(fleet.store, robot_id, since, until)


def _check_window(since: datetime | None, until: datetime | None) -> None:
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


async def _check_robot(fleet: FleetDep, robot_id: str | None) -> None:
    """A 404 for a robot that is neither in the fleet nor in the history."""
    if robot_id is not None and robot_id not in fleet.robots:
        rid = robot_id
        if not await fleet.store.call(lambda conn: missions_db.robot_has_missions(conn, rid)):
            raise NotFound(
                f"There is no robot {robot_id!r}, nor any mission of one in the history: "
                "check the id (GET /robots lists the robots)."
            )


def cursor_of(key: CauseKey) -> str:
    """The `next_after` of a page that ended at `key`: opaque, URL-safe, exact (the share's
    float round-trips through JSON)."""
    text = json.dumps([key[0], key[1]], separators=(",", ":"))
    return base64.urlsafe_b64encode(text.encode()).decode().rstrip("=")


def key_of(cursor: str) -> CauseKey:
    """The key a `next_after` cursor holds; a 422 naming `after` for anything else."""
    try:
        raw = base64.urlsafe_b64decode(cursor + "=" * (-len(cursor) % 4))
        share, cause = json.loads(raw.decode())
        if isinstance(share, int) and not isinstance(share, bool):
            share = float(share)
        if isinstance(share, float) and math.isfinite(share) and isinstance(cause, str):
            return share, cause
    except (binascii.Error, UnicodeDecodeError, ValueError, TypeError):
        pass
    raise Invalid(
        [
            field_error(
                ("query", "after"),
                "after is not a cursor of this endpoint: pass the `next_after` of the previous "
                "page unchanged, or leave it out for the first page.",
                cursor,
            )
        ]
    )


@router.get(
    "/history/lateness/causes",
    summary="Every cause of the lateness over a window, by name, largest share first, paged",
    description=(
        "The causes of GET /history/lateness's `by_cause` and `other_causes`, all of them: "
        "over the completed missions that ended in [since, until) (of `robot_id`, or all; "
        "of `kind`, or every kind), the largest share first, then by name. Pass "
        "`next_after` as `after` for the next page. A window with an `until` in the past "
        "pages through a fixed list; without one, missions that end while it is read can "
        "move the causes between pages. Each page sums the whole window again (its cost "
        "grows with the window, not with the page)."
    ),
    operation_id="history_lateness_causes",
    responses=merge(
        UNKNOWN_IN_HISTORY,
        INVALID,
    ),
)
async def history_lateness_causes(
    fleet: FleetDep,
    robot_id: Annotated[str | None, Query(max_length=64, examples=["amr-1"])] = None,
    since: Annotated[ApiTime | None, Query(description="ended at or after; " + WINDOW_TIME)] = None,
    until: Annotated[ApiTime | None, Query(description="ended before; " + WINDOW_TIME)] = None,
    kind: Annotated[CauseKind | None, Query(description="only the causes of this kind")] = None,
    limit: Annotated[int, Query(ge=1, le=CAUSE_PAGE_MAX)] = 200,
    after: Annotated[
        str | None,
        Query(
            min_length=1,
            max_length=CURSOR_CHARS_MAX,
            description="`next_after` of the previous page",
        ),
    ] = None,
) -> CausePage:
    _check_window(since, until)
    key = None if after is None else key_of(after)
    await _check_robot(fleet, robot_id)
    window = history.EndedWindow(
        robot_id,
        None if since is None else unix_of(since),
        None if until is None else unix_of(until),
    )
    rows, total, last = await reports.cause_page(fleet.store, window, kind, limit, key)
    return CausePage(causes=rows, total=total, next_after=None if last is None else cursor_of(last))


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
    return await fleet.history.alerts_page(
        since, until, type, robot_id, mission_id, after_id, limit
    )
