"""/metrics: the service's Prometheus metrics, in a registry of the app's own.

What the fleet holds at any moment (margins, queues, the workers' counts, the store's
queue) is read when Prometheus scrapes, by a collector over the live state (collector.py):
nothing is updated per telemetry record. What happens once (a mission ends, a forecast or a traffic
decision is made, a request is answered) is counted or timed where it happens.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

from prometheus_client import (
    CollectorRegistry,
    Counter,
    Gauge,
    Histogram,
    generate_latest,
)
from prometheus_client.exposition import CONTENT_TYPE_PLAIN_0_0_4
from prometheus_client.registry import Collector
from starlette.routing import BaseRoute, Match
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.fleet.status import ENDED

# The text exposition format in the version every Prometheus reads (the metric names are
# plain ASCII: 1.0.0 would add nothing but a header older servers do not know).
CONTENT_TYPE = CONTENT_TYPE_PLAIN_0_0_4
STREAMS = ("telemetry", "alerts")  # the WebSocket streams, by their hub topic
UNMATCHED = "unmatched"  # the route label of a request no route matches (a 404)
# the method label: any other method a client makes up is "other", not a series of its own
METHODS = frozenset({"GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS"})

# [s] a mission's final lateness: the first bucket holds the missions on time
LATENESS_BUCKETS = (0.0, 1.0, 5.0, 10.0, 30.0, 60.0, 120.0, 300.0, 600.0, 1800.0)
# [s] wall: a forecast of 1000 draws takes about 15 ms, a traffic decision of 100 robots 40 ms
COMPUTE_BUCKETS = (0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5)
HTTP_BUCKETS = (0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0)
# [s] wall, a worker's record to the streams: the worker sends its records every 25 ms
STREAM_BUCKETS = (0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0)
# [s] wall, an alert raised to its webhook's 2xx: milliseconds when the receiver is up,
# up to the retention when it is down for long
DELIVERY_BUCKETS = (0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 300.0,
                    900.0, 3600.0, 21600.0, 86400.0)  # fmt: skip
DELIVERY_RESULTS = ("delivered", "failed", "given_up")  # an attempt's outcome, or a give-up


class Metrics:
    """The app's registry, and the instruments the fleet and the API feed as things happen.
    Each app has its own: two apps in one process (the tests) never share a count."""

    def __init__(self) -> None:
        self.registry = CollectorRegistry()
        # registered in this order, the order of a scrape
        self._add_mission_metrics(self.registry)
        self._add_compute_metrics(self.registry)
        self._add_stream_metrics(self.registry)
        self._add_http_metrics(self.registry)
        self._add_delivery_metrics(self.registry)

    def _add_mission_metrics(self, r: CollectorRegistry) -> None:
        """The missions ended, by outcome, and the completed ones' lateness."""
        self.missions = Counter(
            "ontime_missions",
            "Missions ended, by outcome (completed, cancelled, failed, interrupted).",
            ["outcome"],
            registry=r,
        )
        for status in sorted(ENDED):
            self.missions.labels(status.value)
        self.mission_lateness = Histogram(
            "ontime_mission_lateness_seconds",
            "Final lateness of each completed mission, sim seconds (le=0: on time).",
            buckets=LATENESS_BUCKETS,
            registry=r,
        )

    def _add_compute_metrics(self, r: CollectorRegistry) -> None:
        """The wall time of a forecast and of a traffic decision."""
        self.forecast = Histogram(
            "ontime_forecast_seconds",
            "Wall time of one mission's forecast of lateness (--forecast-samples draws).",
            buckets=COMPUTE_BUCKETS,
            registry=r,
        )
        self.traffic_decision = Histogram(
            "ontime_traffic_decision_seconds",
            "Wall time of one traffic decision for the whole fleet (the right of way, in "
            "a process of its own: the relay of the states runs on, with the last orders).",
            buckets=COMPUTE_BUCKETS,
            registry=r,
        )

    def _add_stream_metrics(self, r: CollectorRegistry) -> None:
        """The streams: a pose's and an alert's latency to them, and their clients."""
        self.telemetry_latency = Histogram(
            "ontime_telemetry_latency_seconds",
            "Wall time from a worker's making a robot's telemetry record to the API process's "
            "handing its pose to the telemetry stream (every pose published, whether or not "
            "a client is connected; a client's next frame takes it, within 50 ms).",
            buckets=STREAM_BUCKETS,
            registry=r,
        )
        self.alert_latency = Histogram(
            "ontime_alert_latency_seconds",
            "Wall time from a worker's making the record an alert is raised on (the "
            "telemetry sample whose margin crosses or that passes the deadline, the "
            "mission's completion) to the alert's handing to the alerts stream. Alerts the "
            "API process raises itself (robot_stuck, worker_failed, mission_predicted_late) "
            "are handed on in the call that raises them and are not counted.",
            buckets=STREAM_BUCKETS,
            registry=r,
        )
        self.websocket_clients = Gauge(
            "ontime_websocket_clients",
            "WebSocket clients connected, per stream (the dashboard's own feed not counted).",
            ["stream"],
            registry=r,
        )
        for stream in STREAMS:
            self.websocket_clients.labels(stream)

    def _add_http_metrics(self, r: CollectorRegistry) -> None:
        """The HTTP requests answered and their durations."""
        self.http_requests = Counter(
            "ontime_http_requests",
            "HTTP requests answered, by method, route template and status (refusals included).",
            ["method", "route", "status"],
            registry=r,
        )
        self.http_duration = Histogram(
            "ontime_http_request_duration_seconds",
            "Wall time from a request's arrival to the end of its answer, by method and route "
            "template.",
            ["method", "route"],
            buckets=HTTP_BUCKETS,
            registry=r,
        )

    def _add_delivery_metrics(self, r: CollectorRegistry) -> None:
        """The alert webhooks' deliveries: their results, those pending and their latency."""
        self.alert_deliveries = Counter(
            "ontime_alert_deliveries",
            "Alert webhook deliveries, by webhook (its number, from 0, in the order "
            "configured), its host and result: delivered (a 2xx), failed (an attempt that "
            "gets retried), given_up (not delivered within the history's retention).",
            ["webhook", "host", "result"],
            registry=r,
        )
        self.alert_deliveries_pending = Gauge(
            "ontime_alert_deliveries_pending",
            "Alert webhook deliveries not yet delivered nor given up, by webhook and host "
            "(as the outbox's last scan counted them).",
            ["webhook", "host"],
            registry=r,
        )
        self.alert_delivery_latency = Histogram(
            "ontime_alert_delivery_latency_seconds",
            "Wall time from an alert's raising to its webhook's 2xx, by webhook and host.",
            ["webhook", "host"],
            buckets=DELIVERY_BUCKETS,
            registry=r,
        )

    def watch(self, collector: Collector) -> Callable[[], None]:
        """Read `collector` (the running service's state) at every scrape; the call that
        stops it."""
        self.registry.register(collector)
        return lambda: self.registry.unregister(collector)

    def exposition(self) -> bytes:
        """The text of a scrape. On the event loop: the fleet's state is read as it stands."""
        return generate_latest(self.registry)


def route_template(scope: Scope, routes: Sequence[BaseRoute]) -> str:
    """The path template of the route that took (or would take) the request: the label of
    /missions/{mission_id}, never the raw path, so that ids do not make new series."""
    path = getattr(scope.get("route"), "path", None)  # set by the route that answered
    if isinstance(path, str):
        return path
    # Refused before routing (by the door): the route that would have taken it.
    partial = None
    for route in routes:
        match, _ = route.matches(scope)
        if match is Match.FULL:
            return str(getattr(route, "path", UNMATCHED))
        if match is Match.PARTIAL and partial is None:  # the path, another method: a 405
            partial = str(getattr(route, "path", UNMATCHED))
    return partial or UNMATCHED


class HttpMetrics:
    """ASGI middleware, the outermost but one: counts and times every HTTP request by its
    route template and status, the door's refusals included."""

    def __init__(self, app: ASGIApp, metrics: Metrics, routes: Sequence[BaseRoute]) -> None:
        self.app = app
        self.metrics = metrics
        self.routes = routes  # the app's routes, in the order they match

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        began = time.perf_counter()
        status = 500  # an app that never answers: the server answers 500 for it

        async def send_status(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = int(message["status"])
            await send(message)

        try:
            await self.app(scope, receive, send_status)
        finally:
            method = str(scope.get("method", "")).upper()
            method = method if method in METHODS else "other"
            route = route_template(scope, self.routes)
            self.metrics.http_requests.labels(method, route, str(status)).inc()
            self.metrics.http_duration.labels(method, route).observe(time.perf_counter() - began)
