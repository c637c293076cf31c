"""robot_stuck: a robot on a mission that stands still with no obstacle of the map in its way."""

from __future__ import annotations

import math
from collections.abc import Container
from dataclasses import dataclass

from service.messages import AlertMsg
from sim.types import Mode

STILL_M = 0.05  # [m] a robot that moved less than this from where it stopped stands still
STUCK_AFTER_S = 60.0  # [s] world time a robot may stand still before robot_stuck
MAX_STUCK_AFTER_S = 86400.0  # [s] one day: the longest stand still a setting may allow


def check_stuck_after(stuck_after_s: float, name: str = "stuck_after_s") -> float:
    """`stuck_after_s` if it is in (0, MAX_STUCK_AFTER_S]; a ValueError naming the setting
    (`name`, as the caller spells it) otherwise."""
    if not (math.isfinite(stuck_after_s) and 0.0 < stuck_after_s <= MAX_STUCK_AFTER_S):
        raise ValueError(
            f"{name} must be in (0, {MAX_STUCK_AFTER_S:g}] s of world time, got {stuck_after_s}."
        )
    return stuck_after_s


@dataclass(frozen=True, slots=True)
class Around:
    """What the fleet knows of a robot's mission at one instant, beyond its true position."""

    mode: Mode | None  # the mode of its latest telemetry
    t_s: float | None  # [s] mission time now
    time: str  # ISO 8601 wall time of now on the world clock
    margin_s: float | None  # the mission's latest margin
    yields_to: str | None  # the robot of the traffic yield in force, if any
    cause: str  # the encounter under way: obstacle:<id>, robot:<id> or unknown
    on_map: Container[str]  # the ids of the obstacles on the map now
    in_way: str | None = None  # an obstacle on the map that holds it through others (a
    # queue behind a robot that waits for it, or one in the stretch it waits to enter)


@dataclass(frozen=True, slots=True)
class Holder:
    """What holds a standing robot, as far as the fleet knows (both None: nothing known)."""

    robot: str | None = None  # the robot it yields to or whose footprint stopped it
    obstacle: str | None = None  # an obstacle still on the map in its way


def holder_of(around: Around, stopped_for: str | None) -> Holder:
    """The robot of the yield in force, else the robot whose footprint the lasers stopped it
    for (`stopped_for`, from its true state), else the encounter's cause: `robot:<id>`, or
    `obstacle:<id>` while that obstacle is on the map (one gone holds nobody). An obstacle
    the fleet found in its way through others (`Around.in_way`) holds it as well: a robot
    in a queue behind one that waits for an obstacle is not stuck while the obstacle stays."""
    robot = around.yields_to or stopped_for
    if robot is not None:
        return Holder(robot=robot, obstacle=around.in_way)
    kind, _, what = around.cause.partition(":")
    if kind == "robot" and what:
        return Holder(robot=what, obstacle=around.in_way)
    if kind == "obstacle" and what in around.on_map:
        return Holder(obstacle=what)
    return Holder(obstacle=around.in_way)


@dataclass(slots=True)
class _Stand:
    mission_id: str
    x: float  # [m] true position where it stopped
    y: float  # [m]
    since_s: float  # [s] world time it has stood there since
    stopped_for: str | None  # the robot its lasers stopped it for, in its latest state
    free_since_s: float  # [s] world time since which no obstacle on the map has held it
    raised: bool = False  # robot_stuck went out in this stand


class StuckWatch:
    """Owns each robot's stand still: where and since when (world time) its true position
    has stayed within `still_m` during the mission it runs, and whether robot_stuck went
    out for it.

    A robot that has stood more than `stuck_after_s` with no obstacle of the map in its way
    raises robot_stuck once per stand: the time an obstacle on the map held it does not
    count (once the obstacle has gone the robot has `stuck_after_s` to drive on). Moving
    more than `still_m` ends the stand without a message and re-arms: the next stand of
    more than `stuck_after_s` raises again. A new mission starts a new stand.
    """

    def __init__(self, stuck_after_s: float = STUCK_AFTER_S, still_m: float = STILL_M) -> None:
        if not (math.isfinite(still_m) and still_m > 0.0):
            raise ValueError(f"still_m must be a positive distance in m, got {still_m}.")
        self.stuck_after_s = check_stuck_after(stuck_after_s)
        self.still_m = still_m
        self._stands: dict[str, _Stand] = {}

    def saw(
        self,
        robot_id: str,
        mission_id: str | None,
        x: float,
        y: float,
        stopped_for: str | None,
        now_s: float,
    ) -> None:
        """A robot's true position (x, y) [m] at world time `now_s`, while it runs
        `mission_id` (None: none); `stopped_for`: the robot its lasers stopped it for."""
        if mission_id is None:
            self._stands.pop(robot_id, None)
            return
        s = self._stands.get(robot_id)
        if s is None or s.mission_id != mission_id or math.hypot(x - s.x, y - s.y) > self.still_m:
            self._stands[robot_id] = _Stand(mission_id, x, y, now_s, stopped_for, now_s)
        else:
            s.stopped_for = stopped_for

    def check(
        self, robot_id: str, mission_id: str, now_s: float, around: Around
    ) -> AlertMsg | None:
        """robot_stuck when the robot running `mission_id` has stood more than
        `stuck_after_s` at `now_s` with no obstacle of the map in its way, once per stand."""
        s = self._stands.get(robot_id)
        if s is None or s.mission_id != mission_id or s.raised:
            return None
        holder = holder_of(around, s.stopped_for)
        if holder.obstacle is not None:
            s.free_since_s = now_s  # a real obstacle: it waits for it to leave, as it should
            return None
        if now_s - s.free_since_s <= self.stuck_after_s:
            return None
        s.raised = True
        return _stuck_alert(robot_id, mission_id, s, now_s - s.since_s, around, holder.robot)

    def forget(self, robot_id: str) -> None:
        """The robot left the fleet."""
        self._stands.pop(robot_id, None)


def _stuck_alert(
    robot_id: str,
    mission_id: str,
    s: _Stand,
    still_s: float,
    around: Around,
    waiting_for: str | None,
) -> AlertMsg:
    why = (
        f"waiting for robot {waiting_for}"
        if waiting_for is not None
        else "with no obstacle known in its way"
    )
    mode = f" (mode {around.mode})" if around.mode is not None else ""
    margin = around.margin_s
    return AlertMsg(
        type="robot_stuck",
        robot_id=robot_id,
        mission_id=mission_id,
        t_s=around.t_s,
        time=around.time,
        margin_s=margin,
        predicted_lateness_s=None if margin is None else max(0.0, -margin),
        message=f"Robot {robot_id} has stood still for {still_s:.1f} s on mission "
        f"{mission_id}, {why}{mode}.",
        waiting_for=waiting_for,
        mode=around.mode,
        still_s=round(still_s, 3),
        x=round(s.x, 3),
        y=round(s.y, 3),
    )
