"""What the dashboard keeps about one robot: its latest pose, its trail, its time series and
reference profiles, with the version counters the renderer redraws by."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

Status = Literal["on_plan", "catching_up", "held", "late", "idle"]
"""How a robot is doing, as its colour says: `on_plan` following with margin >= 0,
`catching_up` on a re-planned profile, `held` stopping, waiting or bypassing for an
obstacle, or yielding to another robot, `late` margin negative (whatever the mode), `idle`
without a mission or done."""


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


def finite(value: float | None) -> float | None:
    """`value` if it is a finite number, else None (NaN and inf show as "no value", as they
    do on the wire, where they are encoded as null)."""
    return value if value is not None and math.isfinite(value) else None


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

    def keep_learnt(self, previous: RobotTrack) -> None:
        """Carry over what `previous` (the same robot before a snapshot) learnt of its
        mission: the trail, the time series and the profiles."""
        self.trail_x, self.trail_y = previous.trail_x, previous.trail_y
        self.trail_status = previous.trail_status
        self.hist_t_s, self.hist_speed_mps = previous.hist_t_s, previous.hist_speed_mps
        self.hist_margin_s = previous.hist_margin_s
        self.planned, self.reconfigured = previous.planned, previous.reconfigured
        self.mission_id = previous.mission_id

    def move(self, x: float, y: float, limits: StateLimits) -> None:
        """The robot is at (x, y) [m] now (its other pose fields set): a new trail point once
        it moved `trail_step_m` or its status changed, and a sample of the time series."""
        self.x, self.y = x, y
        self.has_pose = True
        self.pose_version += 1

        status = self.status
        if (
            not self.trail_x
            or self.trail_status[-1] != status
            or math.hypot(x - self.trail_x[-1], y - self.trail_y[-1]) >= limits.trail_step_m
        ):
            self.trail_x.append(x)
            self.trail_y.append(y)
            self.trail_status.append(status)
            if len(self.trail_x) > limits.trail_max_points:
                # Keep the latest point exactly: the trail must end under the robot.
                last = (self.trail_x[-1], self.trail_y[-1], self.trail_status[-1])
                self.trail_x = [*self.trail_x[:-1:2], last[0]]
                self.trail_y = [*self.trail_y[:-1:2], last[1]]
                self.trail_status = [*self.trail_status[:-1:2], last[2]]
            self.trail_version += 1

        if self.t_s is not None and self.mission_id is not None:
            if self.hist_t_s and self.t_s < self.hist_t_s[-1]:
                return  # out of order: the plots keep time increasing
            self.hist_t_s.append(self.t_s)
            self.hist_speed_mps.append(self.speed_mps if self.speed_mps is not None else math.nan)
            self.hist_margin_s.append(self.margin_s if self.margin_s is not None else math.nan)
            if len(self.hist_t_s) > limits.history_max_samples:
                self.hist_t_s = self.hist_t_s[::2]
                self.hist_speed_mps = self.hist_speed_mps[::2]
                self.hist_margin_s = self.hist_margin_s[::2]
            self.series_version += 1

    def add_profile(self, piece: ProfilePiece, reconfigured: bool, limits: StateLimits) -> None:
        """A reference profile of the current mission: a re-plan's, or a planned one."""
        if reconfigured:
            self.reconfigured.append(piece)
            del self.reconfigured[: -limits.profile_max_pieces]
        else:
            # A planned profile that starts no later than the ones kept is a new plan;
            # one that starts later extends the plan (a profile per leg).
            if self.planned and piece.t_s[0] <= self.planned[0].t_s[0]:
                self.planned = []
            self.planned.append(piece)
            self.planned.sort(key=lambda p: float(p.t_s[0]))
        self.series_version += 1
