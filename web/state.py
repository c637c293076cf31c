"""What the dashboard knows about the fleet: the latest state per robot, kept from stream messages.

`FleetState.apply(msg)` takes any message of docs/streams.md and updates the state in O(1)
(a snapshot is the one exception: it replaces everything). Nothing here imports viser; the
renderer reads the state through `FleetState.lock` and per-item version counters, so that it
redraws only what changed.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any, Literal, Protocol, get_args

import numpy as np

from service.alerts import ON_TIME_TOLERANCE_S
from service.schemas import ENDED_STATUSES, AlertType

Status = Literal["on_plan", "catching_up", "held", "late", "idle"]
"""How a robot is doing, as its colour says: `on_plan` following with margin >= 0,
`catching_up` on a re-planned profile, `held` stopping, waiting or bypassing for an
obstacle, or yielding to another robot, `late` margin negative (whatever the mode), `idle`
without a mission or done."""

ALERT_TYPES: frozenset[str] = frozenset(get_args(AlertType))


@dataclass(frozen=True, slots=True)
class StateLimits:
    """How much `FleetState` keeps; past a limit it thins or drops the oldest."""

    trail_step_m: float = 0.05  # [m] a new trail point once the robot moved this far
    trail_max_points: int = 20_000  # past this a trail keeps every second point
    history_max_samples: int = 4_000  # past this a time series keeps every second sample
    profile_max_pieces: int = 8  # reconfigured profiles kept per mission (the latest)
    recent_max: int = 50  # alerts kept for the panel
    past_missions_kept: int = 20  # per robot: late news of these missions is ignored
    ended_kept: int = 10_000  # ended missions remembered for the on-time figures


class FixtureLike(Protocol):
    """A map fixture: what the dashboard needs of `sim.types.Rect`."""

    @property
    def cx(self) -> float: ...
    @property
    def cy(self) -> float: ...
    @property
    def length_m(self) -> float: ...
    @property
    def width_m(self) -> float: ...
    @property
    def yaw(self) -> float: ...
    @property
    def kind(self) -> str: ...
    @property
    def name(self) -> str: ...


class FabMapLike(Protocol):
    """A fab map: what the dashboard needs of `sim.fabmap.FabMap`."""

    @property
    def name(self) -> str: ...
    @property
    def bounds(self) -> tuple[float, float, float, float]: ...
    @property
    def fixtures(self) -> Sequence[FixtureLike]: ...


@dataclass(frozen=True, slots=True)
class Fixture:
    """A fixture as the scene draws it (from a map object or a snapshot's `map` dict)."""

    cx: float  # [m] centre, world frame
    cy: float  # [m]
    length_m: float  # [m] along its own x axis
    width_m: float  # [m] along its own y axis
    yaw: float = 0.0  # [rad]
    kind: str = "equipment"
    name: str = ""


@dataclass(frozen=True, slots=True)
class MapView:
    """The floor the scene shows: its name, bounds (xmin, ymin, xmax, ymax) [m], fixtures."""

    name: str
    bounds: tuple[float, float, float, float]
    fixtures: tuple[Fixture, ...]

    @staticmethod
    def from_map(fab_map: FabMapLike) -> MapView:
        xmin, ymin, xmax, ymax = (float(v) for v in fab_map.bounds)
        return MapView(
            name=str(fab_map.name),
            bounds=(xmin, ymin, xmax, ymax),
            fixtures=tuple(
                Fixture(
                    float(f.cx),
                    float(f.cy),
                    float(f.length_m),
                    float(f.width_m),
                    float(f.yaw),
                    str(f.kind),
                    str(f.name),
                )
                for f in fab_map.fixtures
            ),
        )

    @staticmethod
    def from_dict(d: Mapping[str, Any]) -> MapView:
        xmin, ymin, xmax, ymax = (float(v) for v in d["bounds"])
        return MapView(
            name=str(d.get("name", "")),
            bounds=(xmin, ymin, xmax, ymax),
            fixtures=tuple(
                Fixture(
                    float(f["cx"]),
                    float(f["cy"]),
                    float(f["length_m"]),
                    float(f["width_m"]),
                    float(f.get("yaw", 0.0)),
                    str(f.get("kind", "equipment")),
                    str(f.get("name", "")),
                )
                for f in d.get("fixtures", ())
            ),
        )


def robot_status(mode: str | None, margin_s: float | None) -> Status:
    """The status a robot's colour shows, from its navigator mode and its margin [s]."""
    if margin_s is not None and margin_s < 0:
        return "late"
    if mode == "recovering":
        return "catching_up"
    if mode in ("stopping", "waiting", "bypassing", "yielding"):
        return "held"
    if mode == "following":
        return "on_plan"
    return "idle"


@dataclass(slots=True)
class ProfilePiece:
    """One reference speed profile: v_mps [m/s] at t_s [s since mission start], shape (K,)."""

    t_s: np.ndarray
    v_mps: np.ndarray


@dataclass(slots=True)
class RobotTrack:
    """Everything the dashboard keeps about one robot; reset when its mission changes."""

    robot_id: str
    mission_id: str | None = None
    # Latest pose.
    x: float = 0.0  # [m]
    y: float = 0.0  # [m]
    theta: float = 0.0  # [rad]
    t_s: float | None = None  # [s] since mission start
    mode: str = "idle"
    leg: int | None = None
    margin_s: float | None = None
    lateness_s: float | None = None
    speed_mps: float | None = None
    v_ref_mps: float | None = None
    has_pose: bool = False
    # The mission's planned path: start then each waypoint, shape (K, 2) [m].
    path_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    # The trail actually driven: points [m] and the status at each.
    trail_x: list[float] = field(default_factory=list)
    trail_y: list[float] = field(default_factory=list)
    trail_status: list[Status] = field(default_factory=list)
    # Time series for the plots, one sample per pose with a mission time.
    hist_t_s: list[float] = field(default_factory=list)
    hist_speed_mps: list[float] = field(default_factory=list)
    hist_margin_s: list[float] = field(default_factory=list)
    # Reference profiles of the current mission.
    planned: list[ProfilePiece] = field(default_factory=list)
    reconfigured: list[ProfilePiece] = field(default_factory=list)
    past_missions: list[str] = field(default_factory=list)  # left behind: late news ignored
    # Versions: bumped whenever the matching part changes.
    pose_version: int = 0
    path_version: int = 0
    trail_version: int = 0
    series_version: int = 0

    @property
    def status(self) -> Status:
        return robot_status(self.mode, self.margin_s)

    def reset_mission(self, mission_id: str | None) -> None:
        """Start over for a new mission: the trail, the time series and the profiles go."""
        self.mission_id = mission_id
        self.path_xy = np.zeros((0, 2))
        self.trail_x, self.trail_y, self.trail_status = [], [], []
        self.hist_t_s, self.hist_speed_mps, self.hist_margin_s = [], [], []
        self.planned, self.reconfigured = [], []
        self.path_version += 1
        self.trail_version += 1
        self.series_version += 1


@dataclass(frozen=True, slots=True)
class EndedMission:
    """A mission the dashboard saw end: when (wall clock, UTC), on which robot, how late."""

    ended_at: datetime
    robot_id: str
    completed: bool
    lateness_s: float  # [s] 0 when on time


@dataclass(frozen=True, slots=True)
class LatenessSummary:
    """On-time share and mean lateness over the missions completed in a window."""

    completed: int
    on_time: int
    mean_lateness_s: float | None  # [s] over the completed missions
    source: Literal["history", "seen"]  # the service's history, or what the dashboard saw

    @property
    def on_time_pct(self) -> float | None:
        return 100.0 * self.on_time / self.completed if self.completed else None

    @staticmethod
    def from_ended(ended: Sequence[EndedMission], since: datetime) -> LatenessSummary:
        """The rule of GET /history/lateness: completed missions only; on time when at most
        ON_TIME_TOLERANCE_S late."""
        lat = [e.lateness_s for e in ended if e.completed and e.ended_at >= since]
        on_time = sum(1 for x in lat if x <= ON_TIME_TOLERANCE_S)
        mean = sum(lat) / len(lat) if lat else None
        return LatenessSummary(len(lat), on_time, mean, "seen")

    @staticmethod
    def from_report(report: Any) -> LatenessSummary | None:
        """From a GET /history/lateness answer (JSON): its per-robot counts summed, the mean
        weighted by completed missions. None if it holds no per-robot list it can read."""
        if not isinstance(report, Mapping):
            return None
        robots = report.get("robots", report.get("by_robot"))
        if not isinstance(robots, Sequence) or isinstance(robots, str):
            return None
        completed = on_time = 0
        total_s = 0.0
        for r in robots:
            if not isinstance(r, Mapping):
                continue
            n = r.get("completed")
            ok = r.get("on_time")
            if not isinstance(n, int) or not isinstance(ok, int) or n <= 0:
                continue
            completed += n
            on_time += ok
            total_s += n * (_num(r.get("mean_lateness_s")) or 0.0)
        mean = total_s / completed if completed else None
        return LatenessSummary(completed, on_time, mean, "history")


def _is_live(mission: Mapping[str, Any]) -> bool:
    return bool(mission) and str(mission.get("status", "")) not in ENDED_STATUSES


def _num(value: Any) -> float | None:
    """A finite float, or None (JSON null, missing, NaN)."""
    if value is None:
        return None
    try:
        f = float(value)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def path_from_mission(mission: Mapping[str, Any]) -> np.ndarray:
    """The planned path of a mission: its start, then every waypoint, shape (K, 2) [m]."""
    points: list[tuple[float, float]] = []
    start = mission.get("start")
    if isinstance(start, Mapping) and _num(start.get("x")) is not None:
        points.append((float(start["x"]), float(start["y"])))
    for wp in mission.get("waypoints") or ():
        if isinstance(wp, Mapping) and _num(wp.get("x")) is not None:
            points.append((float(wp["x"]), float(wp["y"])))
    return np.asarray(points, dtype=np.float64).reshape(-1, 2)


class FleetState:
    """The latest state of the fleet, kept from stream messages; safe to use from any thread.

    Writers call `apply`; a reader holds `lock` while it copies what it needs.
    """

    def __init__(self, fab_map: MapView | None = None, limits: StateLimits = StateLimits()) -> None:
        self.limits = limits
        self.lock = threading.Lock()
        self.map: MapView | None = fab_map
        self.map_version = 0
        self.robots: dict[str, RobotTrack] = {}
        self.roster_version = 0  # bumped when a robot appears or goes
        self._ids: tuple[int, list[str]] | None = None  # (roster_version, robot_ids())
        self.missions: dict[str, dict[str, Any]] = {}
        self.live: dict[str, dict[str, dict[str, Any]]] = {}  # robot -> its live missions by id
        self.schedule_version = 0  # bumped when a live mission changes
        self.ended: deque[EndedMission] = deque(maxlen=limits.ended_kept)
        self.obstacles: dict[str, dict[str, Any]] = {}
        self.obstacles_version = 0
        # the traffic decisions in force: who waits where for whom (`traffic` messages)
        self.yields: list[dict[str, Any]] = []
        self.yields_version = 0
        # and the stretches reserved: robot -> the points ahead of it it holds up to
        self.reservations: dict[str, list[tuple[float, float]]] = {}
        self.alerts: deque[tuple[int, dict[str, Any]]] = deque(maxlen=limits.recent_max)
        self.alerts_seq = 0  # sequence number of the latest alert
        self.ignored = 0  # messages of a type the dashboard does not know

    # -- writing -------------------------------------------------------------------------

    def apply(self, msg: Mapping[str, Any]) -> None:
        """Update the state from one stream message (unknown types are counted, not raised)."""
        kind = msg.get("type")
        with self.lock:
            if kind == "pose":
                self._pose(msg)
            elif kind == "profile":
                self._profile(msg)
            elif kind == "mission":
                mission = msg.get("mission")
                if isinstance(mission, Mapping):
                    self._mission(mission)
            elif kind == "obstacle":
                self._obstacle(msg)
            elif kind == "event":
                pass  # a navigator event: nothing on the dashboard shows it
            elif kind in ALERT_TYPES:
                self.alerts_seq += 1
                self.alerts.append((self.alerts_seq, dict(msg)))
            elif kind == "traffic":
                self._yields(msg.get("yields"))
                self._reservations(msg.get("reservations"))
            elif kind == "snapshot":
                self._snapshot(msg)
                self._yields(msg.get("yields"))
                self._reservations(msg.get("reservations"))
            else:
                self.ignored += 1

    def _yields(self, yields: Any) -> None:
        shown = [dict(y) for y in yields or () if isinstance(y, Mapping) and y.get("robot_id")]
        if shown != self.yields:
            self.yields = shown
            self.yields_version += 1

    def _reservations(self, reservations: Any) -> None:
        held: dict[str, list[tuple[float, float]]] = {}
        for r in reservations or ():
            if not isinstance(r, Mapping) or not isinstance(r.get("robot_id"), str):
                continue
            path = []
            for p in r.get("path") or ():
                xy = tuple(map(_num, p)) if isinstance(p, Sequence) and len(p) == 2 else ()
                if len(xy) == 2 and xy[0] is not None and xy[1] is not None:
                    path.append((xy[0], xy[1]))
            if path:
                held[r["robot_id"]] = path
        self.reservations = held

    def _track(self, robot_id: str) -> RobotTrack:
        track = self.robots.get(robot_id)
        if track is None:
            track = self.robots[robot_id] = RobotTrack(robot_id)
            self.roster_version += 1
        return track

    def _follow_mission(self, track: RobotTrack, mission_id: Any) -> bool:
        """A message of another mission than the robot's current one starts that mission;
        one of a mission the robot already left is late news: False, ignore it."""
        if mission_id is None or str(mission_id) == track.mission_id:
            return True
        if str(mission_id) in track.past_missions:
            return False
        if track.mission_id is not None:
            track.past_missions.append(track.mission_id)
            del track.past_missions[: -self.limits.past_missions_kept]
        track.reset_mission(str(mission_id))
        mission = self.missions.get(str(mission_id))
        if mission is not None:
            track.path_xy = path_from_mission(mission)
        return True

    def _pose(self, msg: Mapping[str, Any]) -> None:
        track = self._track(str(msg["robot_id"]))
        if not self._follow_mission(track, msg.get("mission_id")):
            return
        x, y = _num(msg.get("x")), _num(msg.get("y"))
        if x is None or y is None:
            return
        track.x, track.y = x, y
        track.theta = _num(msg.get("theta")) or 0.0
        track.t_s = _num(msg.get("t_s"))
        track.mode = str(msg.get("mode") or "idle")
        leg = msg.get("leg")
        track.leg = int(leg) if isinstance(leg, int | float) else None
        track.margin_s = _num(msg.get("margin_s"))
        track.lateness_s = _num(msg.get("lateness_s"))
        track.speed_mps = _num(msg.get("speed_mps"))
        track.v_ref_mps = _num(msg.get("v_ref_mps"))
        track.has_pose = True
        track.pose_version += 1

        status = track.status
        if (
            not track.trail_x
            or track.trail_status[-1] != status
            or math.hypot(x - track.trail_x[-1], y - track.trail_y[-1]) >= self.limits.trail_step_m
        ):
            track.trail_x.append(x)
            track.trail_y.append(y)
            track.trail_status.append(status)
            if len(track.trail_x) > self.limits.trail_max_points:
                # Keep the latest point exactly: the trail must end under the robot.
                last = (track.trail_x[-1], track.trail_y[-1], track.trail_status[-1])
                track.trail_x = [*track.trail_x[:-1:2], last[0]]
                track.trail_y = [*track.trail_y[:-1:2], last[1]]
                track.trail_status = [*track.trail_status[:-1:2], last[2]]
            track.trail_version += 1

        if track.t_s is not None and track.mission_id is not None:
            if track.hist_t_s and track.t_s < track.hist_t_s[-1]:
                return  # out of order: the plots keep time increasing
            track.hist_t_s.append(track.t_s)
            track.hist_speed_mps.append(
                track.speed_mps if track.speed_mps is not None else math.nan
            )
            track.hist_margin_s.append(track.margin_s if track.margin_s is not None else math.nan)
            if len(track.hist_t_s) > self.limits.history_max_samples:
                track.hist_t_s = track.hist_t_s[::2]
                track.hist_speed_mps = track.hist_speed_mps[::2]
                track.hist_margin_s = track.hist_margin_s[::2]
            track.series_version += 1

    def _profile(self, msg: Mapping[str, Any]) -> None:
        track = self._track(str(msg["robot_id"]))
        if not self._follow_mission(track, msg.get("mission_id")):
            return
        t = np.asarray(msg.get("t_s") or (), dtype=np.float64).ravel()
        v = np.asarray(msg.get("v_mps") or (), dtype=np.float64).ravel()
        if t.size == 0 or t.shape != v.shape:
            self.ignored += 1
            return
        order = np.argsort(t, kind="stable")
        piece = ProfilePiece(t[order], v[order])
        if msg.get("reason") == "reconfigured":
            track.reconfigured.append(piece)
            del track.reconfigured[: -self.limits.profile_max_pieces]
        else:
            # A planned profile that starts no later than the ones kept is a new plan;
            # one that starts later extends the plan (a profile per leg).
            if track.planned and piece.t_s[0] <= track.planned[0].t_s[0]:
                track.planned = []
            track.planned.append(piece)
            track.planned.sort(key=lambda p: float(p.t_s[0]))
        track.series_version += 1

    def _mission(self, mission: Mapping[str, Any]) -> None:
        mission_id = mission.get("id")
        if mission_id is None:
            self.ignored += 1
            return
        previous = self.missions.get(str(mission_id))
        self.missions[str(mission_id)] = dict(mission)
        robot_id = mission.get("robot_id")
        if robot_id is None:
            return
        self._keep_live(str(robot_id), str(mission_id), mission)
        if not _is_live(mission) and (previous is None or _is_live(previous)):
            self._ended(str(robot_id), mission)
        track = self._track(str(robot_id))
        if track.mission_id == str(mission_id):
            path = path_from_mission(mission)
            if not np.array_equal(path, track.path_xy):
                track.path_xy = path
                track.path_version += 1
        elif _is_live(mission) and (
            track.mission_id is None or not _is_live(self.missions.get(track.mission_id, {}))
        ):
            # The robot has nothing running: show the new mission's path at once. (A mission
            # queued behind a running one takes over with its first pose or profile.)
            self._follow_mission(track, mission_id)

    def _keep_live(self, robot_id: str, mission_id: str, mission: Mapping[str, Any]) -> None:
        live = self.live.setdefault(robot_id, {})
        if _is_live(mission):
            live[mission_id] = dict(mission)
            self.schedule_version += 1
        elif live.pop(mission_id, None) is not None:
            self.schedule_version += 1
            if not live:
                del self.live[robot_id]

    def _ended(self, robot_id: str, mission: Mapping[str, Any]) -> None:
        ended_at = parse_time(mission.get("ended_at"))
        if ended_at is None:
            return
        self.ended.append(
            EndedMission(
                ended_at,
                robot_id,
                str(mission.get("status")) == "completed",
                max(0.0, _num(mission.get("lateness_s")) or 0.0),
            )
        )

    def _obstacle(self, msg: Mapping[str, Any]) -> None:
        obstacle = msg.get("obstacle")
        if not isinstance(obstacle, Mapping) or obstacle.get("id") is None:
            self.ignored += 1
            return
        obstacle_id = str(obstacle["id"])
        if msg.get("event") == "removed":
            if self.obstacles.pop(obstacle_id, None) is not None:
                self.obstacles_version += 1
        elif self.obstacles.get(obstacle_id) != obstacle:  # a repeat changes nothing
            self.obstacles[obstacle_id] = dict(obstacle)
            self.obstacles_version += 1

    def _snapshot(self, msg: Mapping[str, Any]) -> None:
        map_dict = msg.get("map")
        if isinstance(map_dict, Mapping) and "bounds" in map_dict:
            view = MapView.from_dict(map_dict)
            if view != self.map:
                self.map = view
                self.map_version += 1
        old = self.robots
        self.robots = {}
        self.missions = {}
        self.live = {}
        self.schedule_version += 1
        for mission in msg.get("missions") or ():
            if isinstance(mission, Mapping) and mission.get("id") is not None:
                self.missions[str(mission["id"])] = dict(mission)
                if mission.get("robot_id") is not None:
                    self._keep_live(str(mission["robot_id"]), str(mission["id"]), mission)
        for robot in msg.get("robots") or ():
            if not isinstance(robot, Mapping):
                continue
            robot_id = robot.get("id", robot.get("robot_id"))
            if robot_id is None:
                continue
            previous = old.get(str(robot_id))
            track = self._track(str(robot_id))
            if previous is not None:  # keep versions increasing across snapshots
                track.pose_version = previous.pose_version
                track.path_version = previous.path_version
                track.trail_version = previous.trail_version
                track.series_version = previous.series_version
            mission_id = robot.get("mission_id")
            if previous is not None and previous.mission_id == mission_id:
                # Same mission: keep what was learnt of it.
                track.trail_x, track.trail_y = previous.trail_x, previous.trail_y
                track.trail_status = previous.trail_status
                track.hist_t_s, track.hist_speed_mps = previous.hist_t_s, previous.hist_speed_mps
                track.hist_margin_s = previous.hist_margin_s
                track.planned, track.reconfigured = previous.planned, previous.reconfigured
                track.mission_id = previous.mission_id
            else:
                self._follow_mission(track, mission_id)
            if track.mission_id is not None and track.mission_id in self.missions:
                track.path_xy = path_from_mission(self.missions[track.mission_id])
            track.path_version += 1
            nested = robot.get("pose")
            pose: Mapping[str, Any] = nested if isinstance(nested, Mapping) else robot
            if _num(pose.get("x")) is not None and _num(pose.get("y")) is not None:
                self._pose({**robot, **pose, "robot_id": robot_id, "mission_id": track.mission_id})
        self.roster_version += 1
        self.obstacles = {}
        for obstacle in msg.get("obstacles") or ():
            if isinstance(obstacle, Mapping) and obstacle.get("id") is not None:
                self.obstacles[str(obstacle["id"])] = dict(obstacle)
        self.obstacles_version += 1

    # -- reading (hold `lock`, but for obstacles_since, which takes it) -----------------

    def robot_ids(self) -> list[str]:
        """The robots in natural order (r2 before r10); sorted again only when the roster
        changed (a thousand robots are read at every render pass)."""
        cached = self._ids
        if cached is None or cached[0] != self.roster_version or len(cached[1]) != len(self.robots):
            cached = self._ids = (self.roster_version, sorted(self.robots, key=natural_key))
        return list(cached[1])

    def live_missions(self) -> dict[str, list[dict[str, Any]]]:
        """Each robot's running and queued missions (copies), as the dashboard last heard."""
        return {r: [dict(m) for m in ms.values()] for r, ms in self.live.items()}

    def obstacles_since(self, version: int) -> tuple[int, dict[str, dict[str, Any]]] | None:
        """(version, a copy of the obstacles) if they changed since `version`, else None."""
        with self.lock:
            if self.obstacles_version == version:
                return None
            return self.obstacles_version, {k: dict(v) for k, v in self.obstacles.items()}

    def alerts_after(self, seq: int) -> list[tuple[int, dict[str, Any]]]:
        """Alerts with a sequence number above `seq`, oldest first."""
        return [(s, a) for s, a in self.alerts if s > seq]


def parse_time(value: Any) -> datetime | None:
    """An ISO 8601 time as an aware UTC datetime (UTC if it has no zone), or None."""
    if not isinstance(value, str) or not value:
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
