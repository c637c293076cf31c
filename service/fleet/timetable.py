"""The robots' queues as predicted: when each mission starts and ends, streamed when it moves."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from service.alerts import AlertEngine
from service.clock import Clock, iso_from_unix
from service.fleet.publish import Publisher
from service.fleet.robots import Robots
from service.fleet.schedule import (
    Prediction,
    Queued,
    predict,
    queued_end_world,
    running_end_world,
)
from service.fleet.state import MissionState, RobotState
from sim.types import Pose

RESCHEDULE_PERIOD_S = 0.5  # [s] wall: a queue is predicted again at most this often
PREDICTION_STEP_S = 0.01  # [s] a queued mission's prediction that moves more is streamed


@dataclass(frozen=True, slots=True)
class Free:
    """When a robot is predicted to be free for its queue."""

    world_s: float  # [s] world time
    busy_with: str | None  # the mission it is busy with until then; None: it is free now


class Timetable:
    """Each robot's queue predicted from the live missions, again when they move."""

    def __init__(
        self,
        clock: Clock,
        live: dict[str, MissionState],
        robots: Robots,
        alerts: AlertEngine,
        publish: Publisher,
        publish_mission: Callable[[MissionState], None],
    ) -> None:
        self.clock = clock
        self.live = live  # queued and running, by id
        self.robots = robots
        self.alerts = alerts
        self.publish = publish
        self.publish_mission = publish_mission  # streams a mission as it is now
        self._dirty: set[str] = set()  # robots whose queue is due to be predicted again
        self._rescheduled: dict[str, float] = {}  # robot -> [s] unix of its last prediction

    def plan_start(self, r: RobotState) -> Pose:
        """Where the robot's next mission starts: where its queue ends, or where it is."""
        last = r.queue[-1] if r.queue else r.mission_id
        if last is not None:
            wp = self.live[last].spec.waypoints[-1]
            return Pose(wp.x, wp.y, wp.theta)
        return r.pose

    def _queued(self, m: MissionState) -> Queued:
        return Queued(
            m.id,
            m.deadline_world,
            m.plan.legs[-1].planned_end_s - m.plan.legs[0].planned_start_s,
            m.plan.min_duration_s,
            m.start_at_world,
        )

    def start_of(self, r: RobotState, m: MissionState) -> float:
        """[s] The world time mission `m` starts at once robot `r` takes it: when the robot
        became free for it, not before the mission was submitted nor before its start_at.
        The start command carries it and the worker runs the mission from then however late
        the command reaches it: a mission whose start is on its way is predicted from it,
        never from now."""
        created = self.clock.world_of_unix(m.record.created_unix)
        return max(r.free_world, created, m.start_at_world or -math.inf)

    def free(self, r: RobotState) -> Free:
        """When the robot is predicted to be free for its queue, and the mission it is
        busy with until then."""
        now = self.clock.now()
        m = self.live.get(r.mission_id) if r.mission_id is not None else None
        if m is None:
            return Free(now, None)
        if m.started_world is None:  # the start is on its way
            end = queued_end_world(self.start_of(r, m), self._queued(m))
            return Free(max(end, now), m.id)
        rec = m.record
        margin = rec.margin_s if rec.margin_s is not None else m.plan.margin_start_s
        end = running_end_world(
            m.started_world, m.plan.legs[-1].planned_end_s, m.deadline_world, margin
        )
        return Free(max(end, now), m.id)

    def predictions(self, r: RobotState) -> list[Prediction]:
        free = self.free(r)
        return predict(
            free.world_s, free.busy_with, [self._queued(self.live[mid]) for mid in r.queue]
        )

    def expected_end_world(self, r: RobotState) -> float:
        """When the robot's queue is predicted to be done, in world time."""
        preds = self.predictions(r)
        return preds[-1].end_world_s if preds else self.free(r).world_s

    def mark(self, r: RobotState) -> None:
        """The robot's running mission has a new margin: its predicted end, and its queue,
        are predicted again soon."""
        self._dirty.add(r.id)

    def reschedule_due(self) -> None:
        """Predict again the queues whose running mission changed its prediction, each at
        most once per RESCHEDULE_PERIOD_S of wall time."""
        now = self.clock.unix_now()
        for rid in list(self._dirty):
            if now - self._rescheduled.get(rid, -math.inf) < RESCHEDULE_PERIOD_S:
                continue
            self._dirty.discard(rid)
            r = self.robots.by_id.get(rid)
            if r is not None:
                self.reschedule(r)

    def reschedule(self, r: RobotState, publish: bool = True) -> None:
        """Predict the robot's queue again; stream each queued mission whose prediction
        moved, and raise mission_predicted_late for one whose margin went negative."""
        self._rescheduled[r.id] = self.clock.unix_now()
        self._dirty.discard(r.id)
        running = self.live.get(r.mission_id) if r.mission_id is not None else None
        free = self.free(r).world_s
        if running is not None and running.started_world is not None:
            end_unix = self.clock.wall_of(free)
            shown = running.record.predicted_end_unix
            running.record.predicted_end_unix = end_unix
            step = PREDICTION_STEP_S / running.record.speed
            if publish and (shown is None or abs(end_unix - shown) > step):
                self.publish_mission(running)
        when = iso_from_unix(self.clock.unix_now())
        for p in self.predictions(r):
            m = self.live[p.mission_id]
            rec = m.record
            start_unix = self.clock.wall_of(p.start_world_s)
            end_unix = self.clock.wall_of(p.end_world_s)
            moved = (
                rec.expected_start_unix is None
                or abs(start_unix - rec.expected_start_unix) * rec.speed > PREDICTION_STEP_S
                or rec.predicted_end_unix is None
                or abs(end_unix - rec.predicted_end_unix) * rec.speed > PREDICTION_STEP_S
                or rec.margin_s is None
                or abs(p.margin_s - rec.margin_s) > PREDICTION_STEP_S
            )
            if moved:
                rec.expected_start_unix = start_unix
                rec.predicted_end_unix = end_unix
                rec.deadline_s = m.deadline_world - p.start_world_s
                rec.margin_s = rec.margin_start_s = p.margin_s
                rec.predicted_lateness_s = p.lateness_s
                if publish:
                    self.publish_mission(m)
            self.publish.alerts(
                self.alerts.on_prediction(r.id, m.id, when, p.margin_s, self._why_late(m, p))
            )

    def _why_late(self, m: MissionState, p: Prediction) -> str:
        """What makes a queued mission late, in words: the mission ahead and its cause."""
        if m.start_at_world is not None and p.start_world_s <= m.start_at_world:
            return f"its start_at ({m.record.start_at}) leaves too little time before its deadline."
        if p.ahead_id is None:
            return "its deadline cannot be met even at the max limits from now."
        ahead = self.live.get(p.ahead_id)
        if ahead is None:
            return f"it starts after mission {p.ahead_id}."
        lateness = max(0.0, -(ahead.record.margin_s or 0.0))
        if ahead.started_world is None:
            cause = (
                f"which is itself queued and predicted {lateness:.1f} s late"
                if lateness > 0
                else "which is itself queued"
            )
        elif lateness > 0:
            cause = f"which is predicted {lateness:.1f} s late because of {ahead.causes.leading()}"
        else:
            cause = "which is on time but ends too late for this deadline"
        return f"it starts after mission {p.ahead_id} on the same robot, {cause}."
