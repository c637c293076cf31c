"""/metrics: the Prometheus scrape, behind the same door as every other read."""

from __future__ import annotations

from fastapi import APIRouter, Request, Response

from service.metrics import CONTENT_TYPE, Metrics

router = APIRouter(tags=["metrics"])

EXAMPLE = """\
# HELP ontime_robot_margin_seconds Compensable-delay margin of the robot's running mission, \
sim seconds (negative: predicted late). Only robots that run a mission.
# TYPE ontime_robot_margin_seconds gauge
ontime_robot_margin_seconds{robot_id="amr-1"} 12.5
# HELP ontime_missions_total Missions ended, by outcome (completed, cancelled, failed, \
interrupted).
# TYPE ontime_missions_total counter
ontime_missions_total{outcome="completed"} 3.0
"""


@router.get(
    "/metrics",
    summary="Prometheus metrics: margins, lateness, missions, workers, store, streams, HTTP",
    operation_id="metrics",
    response_class=Response,
    responses={
        200: {
            "description": "The Prometheus text exposition format (README: Metrics lists "
            "every name). Read with ONTIME_TOKEN or ONTIME_READ_TOKEN when a token is set.",
            "content": {"text/plain": {"schema": {"type": "string"}, "example": EXAMPLE}},
        }
    },
)
async def metrics(request: Request) -> Response:
    # `async`: the collector reads the fleet's state on the event loop, where it changes.
    registry: Metrics = request.app.state.metrics
    return Response(registry.exposition(), media_type=CONTENT_TYPE)
