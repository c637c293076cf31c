"""What /metrics reads from the live state at every scrape (margins, queues, the workers'
and the store's counts): nothing is updated per telemetry record."""

from __future__ import annotations

from collections.abc import Iterator
from typing import TYPE_CHECKING

from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, Metric
from prometheus_client.registry import Collector

from service.fleet.core import Fleet
from service.store import Store
from service.vda5050.inbound import Reason
from service.workers.backend import WorkerBackend

if TYPE_CHECKING:
    from service.vda5050.bridge import VdaBridge


class FleetCollector(Collector):
    """The gauges and the workers' and store's counters, read from the live state."""

    def __init__(
        self,
        fleet: Fleet,
        backend: WorkerBackend,
        store: Store,
        vehicles: VdaBridge | None = None,
    ) -> None:
        self.fleet = fleet
        self.backend = backend
        self.store = store
        self.vehicles = vehicles

    def collect(self) -> Iterator[Metric]:
        yield from self._robots()
        yield from self._workers()
        yield from self._traffic()
        yield from self._store()
        if self.vehicles is not None:
            yield from _vda5050(self.vehicles)

    def _robots(self) -> Iterator[Metric]:
        """The robots' count, and each one's margin, predicted lateness and queue."""
        fleet = self.fleet
        margin = GaugeMetricFamily(
            "ontime_robot_margin_seconds",
            "Compensable-delay margin of the robot's running mission, sim seconds (negative: "
            "predicted late). Only robots that run a mission.",
            labels=["robot_id"],
        )
        lateness = GaugeMetricFamily(
            "ontime_robot_predicted_lateness_seconds",
            "Predicted lateness of the robot's running mission, sim seconds. Only robots that "
            "run a mission.",
            labels=["robot_id"],
        )
        queued = GaugeMetricFamily(
            "ontime_robot_queue_length",
            "Missions queued behind the robot's running one.",
            labels=["robot_id"],
        )
        for robot in fleet.robots_public():
            if robot.margin_s is not None:
                margin.add_metric([robot.id], robot.margin_s)
            if robot.lateness_s is not None:
                lateness.add_metric([robot.id], robot.lateness_s)
        for rid, state in fleet.robots.items():
            queued.add_metric([rid], len(state.queue))
        yield GaugeMetricFamily("ontime_robots", "Robots in the fleet.", value=len(fleet.robots))
        yield margin
        yield lateness
        yield queued

    def _workers(self) -> Iterator[Metric]:
        """Each worker slot's control periods (late ones too), restarts and liveness."""
        steps = CounterMetricFamily(
            "ontime_worker_control_periods",
            "Control periods stepped, per worker slot (its restarted processes included).",
            labels=["worker"],
        )
        late = CounterMetricFamily(
            "ontime_worker_control_periods_late",
            "Control periods stepped more than one period late, per worker slot.",
            labels=["worker"],
        )
        restarts = CounterMetricFamily(
            "ontime_worker_restarts",
            "Times the worker slot's process died and was restarted.",
            labels=["worker"],
        )
        up = GaugeMetricFamily(
            "ontime_worker_up",
            "1 when the worker's process is alive and has reported since it (re)started.",
            labels=["worker"],
        )
        for w in self.backend.status():
            label = [str(w.index)]
            steps.add_metric(label, w.earlier_steps + w.steps)
            late.add_metric(label, w.earlier_late_steps + w.late_steps)
            restarts.add_metric(label, w.restarts)
            up.add_metric(label, 1.0 if w.ready else 0.0)
        yield steps
        yield late
        yield restarts
        yield up

    def _traffic(self) -> Iterator[Metric]:
        """The least gap between two robots, at the last traffic tick and ever."""
        traffic = self.fleet.traffic
        yield GaugeMetricFamily(
            "ontime_robot_gap_meters",
            "Least distance between two robots' chassis at the last traffic tick (true poses; "
            "10 when none is closer).",
            value=traffic.gap_m,
        )
        yield GaugeMetricFamily(
            "ontime_robot_gap_least_meters",
            "Least distance between two robots' chassis at any traffic tick since the service "
            "started (the protective field keeps it at 0.3 m or more).",
            value=traffic.least_gap_m,
        )

    def _store(self) -> Iterator[Metric]:
        """The history's writer: its queue and the rows it wrote."""
        yield GaugeMetricFamily(
            "ontime_store_queue_depth",
            "Jobs waiting for the history's writer thread.",
            value=self.store.queued,
        )
        yield CounterMetricFamily(
            "ontime_store_rows_written",
            "Rows the history's writer inserted, updated or deleted.",
            value=self.store.rows_written,
        )


def _vda5050(vehicles: VdaBridge) -> Iterator[Metric]:
    """The VDA 5050 vehicles' inbound messages refused, by reason, and the broker's link."""
    refused = CounterMetricFamily(
        "ontime_vda5050_messages_refused",
        "Inbound VDA 5050 messages refused, by reason (malformed, unknown_vehicle, "
        "wrong_version, out_of_order).",
        labels=["reason"],
    )
    for reason in Reason:
        refused.add_metric([reason.value], vehicles.inbox.refused[reason])
    yield refused
    link = vehicles.outbox.link
    yield GaugeMetricFamily(
        "ontime_vda5050_broker_connected",
        "1 while the service's MQTT connection to the vehicles' broker is up.",
        value=1.0 if link is not None and link.connected else 0.0,
    )
