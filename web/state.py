"""What the dashboard knows about the fleet: the latest state per robot, kept from stream messages.

`FleetState.apply(msg)` takes any `service.messages.StreamMessage`, as the hub holds it, and
updates the state in O(1) (a snapshot is the one exception: it replaces everything). Nothing
here imports viser; the renderer reads the state through `FleetState.lock` and per-item
version counters, so that it redraws only what changed. The floor is `web.mapview`'s, a
robot's track `web.track`'s.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from datetime import UTC, datetime
from typing import Any

import numpy as np

from service.messages import (
    AlertMsg,
    EventMsg,
    MissionMsg,
    ObstacleMsg,
    PoseMsg,
    ProfileMsg,
    ReservationOut,
    SnapshotMsg,
    StreamMessage,
    TrafficMsg,
    YieldOut,
)
from service.schemas import ENDED_STATUSES, MissionPublic, ObstaclePublic, RobotPublic
from web.lateness import EndedMission
from web.mapview import MapView
from web.track import ProfilePiece, RobotTrack, StateLimits, finite

DEFAULT_LIMITS = StateLimits()


def _is_live(mission: MissionPublic) -> bool:
    return mission.status not in ENDED_STATUSES


def path_from_mission(mission: MissionPublic) -> np.ndarray:
    """The planned path of a mission: its start, then every waypoint, shape (K, 2) [m]."""
    points = [(mission.start.x, mission.start.y)]
    points += [(wp["x"], wp["y"]) for wp in mission.waypoints]
    return np.asarray(points, dtype=np.float64).reshape(-1, 2)


class FleetState:
    """The latest state of the fleet, kept from stream messages; safe to use from any thread.

    Writers call `apply`; a reader holds `lock` while it copies what it needs. The missions,
    obstacles, alerts and traffic decisions are kept as the messages carried them; they are
    replaced, never changed in place, so that a reader may keep one past the lock.
    """

    def __init__(
        self, fab_map: MapView | None = None, limits: StateLimits = DEFAULT_LIMITS
    ) -> None:
        self.limits = limits
        self.lock = threading.Lock()
        self.map: MapView | None = fab_map
        self.map_version = 0
        self.robots: dict[str, RobotTrack] = {}
        self.roster_version = 0  # bumped when a robot appears or goes
        self._ids: tuple[int, list[str]] | None = None  # (roster_version, robot_ids())
        self.missions: dict[str, MissionPublic] = {}
        self.live: dict[str, dict[str, MissionPublic]] = {}  # robot -> its live missions by id
        self.schedule_version = 0  # bumped when a live mission changes
        self.ended: deque[EndedMission] = deque(maxlen=limits.ended_kept)
        self.obstacles: dict[str, ObstaclePublic] = {}
        self.obstacles_version = 0
        # the traffic decisions in force: who waits where for whom (`traffic` messages)
        self.yields: list[YieldOut] = []
        self.yields_version = 0
        # and the stretches reserved: robot -> the points ahead of it it holds up to
        self.reservations: dict[str, list[tuple[float, float]]] = {}
        self.alerts: deque[tuple[int, AlertMsg]] = deque(maxlen=limits.recent_max)
        self.alerts_seq = 0  # sequence number of the latest alert
        self.ignored = 0  # messages the dashboard cannot show (a profile without points)

    # -- writing -------------------------------------------------------------------------

    def apply(self, msg: StreamMessage) -> None:
        """Update the state from one stream message."""
        with self.lock:
            match msg:
                case PoseMsg():
                    self._pose(msg)
                case ProfileMsg():
                    self._profile(msg)
                case MissionMsg():
                    self._mission(msg.mission)
                case ObstacleMsg():
                    self._obstacle(msg)
                case EventMsg():
                    pass  # a navigator event: nothing on the dashboard shows it
                case AlertMsg():
                    self.alerts_seq += 1
                    self.alerts.append((self.alerts_seq, msg))
                case TrafficMsg():
                    self._yields(msg.yields)
                    self._reservations(msg.reservations)
                case SnapshotMsg():
                    self._snapshot(msg)
                    self._yields(msg.yields)
                    self._reservations(msg.reservations)

    def _yields(self, yields: list[YieldOut]) -> None:
        if yields != self.yields:
            self.yields = list(yields)
            self.yields_version += 1

    def _reservations(self, reservations: list[ReservationOut]) -> None:
        held: dict[str, list[tuple[float, float]]] = {}
        for r in reservations:
            path = [(x, y) for x, y in r.path if math.isfinite(x) and math.isfinite(y)]
            if path:
                held[r.robot_id] = path
        self.reservations = held

    def _track(self, robot_id: str) -> RobotTrack:
        track = self.robots.get(robot_id)
        if track is None:
            track = self.robots[robot_id] = RobotTrack(robot_id)
            self.roster_version += 1
        return track

    def _follow_mission(self, track: RobotTrack, mission_id: str | None) -> bool:
        """A message of another mission than the robot's current one starts that mission;
        one of a mission the robot already left is late news: False, ignore it."""
        if mission_id is None or mission_id == track.mission_id:
            return True
        if mission_id in track.past_missions:
            return False
        if track.mission_id is not None:
            track.past_missions.append(track.mission_id)
            del track.past_missions[: -self.limits.past_missions_kept]
        track.reset_mission(mission_id)
        mission = self.missions.get(mission_id)
        if mission is not None:
            track.path_xy = path_from_mission(mission)
        return True

    def _pose(self, msg: PoseMsg) -> None:
        track = self._track(msg.robot_id)
        if self._follow_mission(track, msg.mission_id):
            self._move(track, msg)

    def _move(self, track: RobotTrack, pose: PoseMsg | RobotPublic) -> None:
        """The latest pose of a robot: a pose message's, or a snapshot's robot's."""
        at = pose if isinstance(pose, PoseMsg) else pose.pose
        x, y = finite(at.x), finite(at.y)
        if x is None or y is None:
            return
        track.theta = finite(at.theta) or 0.0
        track.t_s = finite(pose.t_s)
        track.mode = pose.mode
        track.leg = pose.leg
        track.margin_s = finite(pose.margin_s)
        track.lateness_s = finite(pose.lateness_s)
        track.speed_mps = finite(pose.speed_mps)
        track.v_ref_mps = finite(pose.v_ref_mps)
        track.move(x, y, self.limits)

    def _profile(self, msg: ProfileMsg) -> None:
        track = self._track(msg.robot_id)
        if not self._follow_mission(track, msg.mission_id):
            return
        t = np.asarray(msg.t_s, dtype=np.float64).ravel()
        v = np.asarray(msg.v_mps, dtype=np.float64).ravel()
        if t.size == 0 or t.shape != v.shape:
            self.ignored += 1
            return
        order = np.argsort(t, kind="stable")
        track.add_profile(
            ProfilePiece(t[order], v[order]), msg.reason == "reconfigured", self.limits
        )

    def _mission(self, mission: MissionPublic) -> None:
        previous = self.missions.get(mission.id)
        self.missions[mission.id] = mission
        self._keep_live(mission)
        if not _is_live(mission) and (previous is None or _is_live(previous)):
            self._ended(mission)
        track = self._track(mission.robot_id)
        if track.mission_id == mission.id:
            path = path_from_mission(mission)
            if not np.array_equal(path, track.path_xy):
                track.path_xy = path
                track.path_version += 1
        elif _is_live(mission):
            current = self.missions.get(track.mission_id) if track.mission_id else None
            if current is None or not _is_live(current):
                # The robot has nothing running: show the new mission's path at once. (A
                # mission queued behind a running one takes over with its first pose or
                # profile.)
                self._follow_mission(track, mission.id)

    def _keep_live(self, mission: MissionPublic) -> None:
        live = self.live.setdefault(mission.robot_id, {})
        if _is_live(mission):
            live[mission.id] = mission
            self.schedule_version += 1
        elif live.pop(mission.id, None) is not None:
            self.schedule_version += 1
        if not live:
            del self.live[mission.robot_id]

    def _ended(self, mission: MissionPublic) -> None:
        ended_at = parse_time(mission.ended_at)
        if ended_at is None:
            return
        lateness_s = max(0.0, finite(mission.lateness_s) or 0.0)
        completed = mission.status == "completed"
        self.ended.append(EndedMission(ended_at, mission.robot_id, completed, lateness_s))

    def _obstacle(self, msg: ObstacleMsg) -> None:
        obstacle = msg.obstacle
        if msg.event == "removed":
            if self.obstacles.pop(obstacle.id, None) is not None:
                self.obstacles_version += 1
        elif self.obstacles.get(obstacle.id) != obstacle:  # a repeat changes nothing
            self.obstacles[obstacle.id] = obstacle
            self.obstacles_version += 1

    def _snapshot(self, msg: SnapshotMsg) -> None:
        if msg.map:
            view = MapView.from_dict(msg.map)
            if view != self.map:
                self.map = view
                self.map_version += 1
        old = self.robots
        self.robots = {}
        self.missions = {}
        self.live = {}
        self.schedule_version += 1
        for mission in msg.missions:
            self.missions[mission.id] = mission
            self._keep_live(mission)
        for robot in msg.robots:
            previous = old.get(robot.id)
            track = self._track(robot.id)
            if previous is not None:  # keep versions increasing across snapshots
                track.pose_version = previous.pose_version
                track.path_version = previous.path_version
                track.trail_version = previous.trail_version
                track.series_version = previous.series_version
            if previous is not None and previous.mission_id == robot.mission_id:
                track.keep_learnt(previous)  # same mission: keep what was learnt of it
            else:
                self._follow_mission(track, robot.mission_id)
            if track.mission_id is not None and track.mission_id in self.missions:
                track.path_xy = path_from_mission(self.missions[track.mission_id])
            track.path_version += 1
            self._move(track, robot)
        self.roster_version += 1
        self.obstacles = {o.id: o for o in msg.obstacles}
        self.obstacles_version += 1

    # -- reading (hold `lock`, but for obstacles_since, which takes it) -----------------

    def robot_ids(self) -> list[str]:
        """The robots in natural order (r2 before r10); sorted again only when the roster
        changed (a thousand robots are read at every render pass)."""
        cached = self._ids
        if cached is None or cached[0] != self.roster_version or len(cached[1]) != len(self.robots):
            cached = self._ids = (self.roster_version, sorted(self.robots, key=natural_key))
        return list(cached[1])

    def live_missions(self) -> dict[str, list[MissionPublic]]:
        """Each robot's running and queued missions, as the dashboard last heard."""
        return {r: list(ms.values()) for r, ms in self.live.items()}

    def obstacles_since(self, version: int) -> tuple[int, dict[str, ObstaclePublic]] | None:
        """(version, a copy of the obstacles) if they changed since `version`, else None."""
        with self.lock:
            if self.obstacles_version == version:
                return None
            return self.obstacles_version, dict(self.obstacles)

    def alerts_after(self, seq: int) -> list[tuple[int, AlertMsg]]:
        """Alerts with a sequence number above `seq`, oldest first."""
        return [(s, a) for s, a in self.alerts if s > seq]


def parse_time(value: str | None) -> datetime | None:
    """An ISO 8601 time as an aware UTC datetime (UTC if it has no zone), or None."""
    if not value:
        return None
    try:
        t = datetime.fromisoformat(value.replace("Z", "+00:00"))
    except ValueError:
        return None
    return (t if t.tzinfo is not None else t.replace(tzinfo=UTC)).astimezone(UTC)


def natural_key(name: str) -> tuple[Any, ...]:
    """Sort r2 before r10."""
    head = name.rstrip("0123456789")
    tail = name[len(head) :]
    return (head, int(tail) if tail else -1, name)
