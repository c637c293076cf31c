"""Trajectory tracking: the straight-line reference and the feedback-linearising eq. (6)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from sim import model, profiles
from sim.params import ControllerParams, RobotParams
from sim.pickling import fast_state
from sim.planning import LegPlan
from sim.profiles import Profile


@dataclass(slots=True)
class Reference:
    """Y_ref and its first two derivatives at one time, world frame: what eq. (6) tracks.

    Built every control period: not frozen, since a frozen dataclass of eleven fields
    costs several times more to build (each field set through `object.__setattr__`)."""

    t_s: float  # [s] mission time it is for
    x: float  # [m]
    y: float  # [m]
    theta: float  # [rad]
    vx: float  # [m/s]
    vy: float  # [m/s]
    omega: float  # [rad/s]
    ax: float  # [m/s²]
    ay: float  # [m/s²]
    alpha: float  # [rad/s²]
    speed_mps: float  # [m/s] along the line, signed as the profile's


@dataclass(slots=True)
class Line:
    """A straight-line reference: origin + s(t) · u, heading θ0 + Δθ · s / length, where s(t)
    is `profile`. The navigator replaces the profile when it re-plans along the same line."""

    ox: float  # [m] origin, world frame
    oy: float  # [m]
    ux: float  # unit direction, world frame
    uy: float
    length: float  # [m]
    theta0: float  # [rad] heading at the origin
    dtheta: float  # [rad] heading change over the length
    profile: Profile

    @classmethod
    def hold(cls, x: float, y: float, theta: float, t: float = 0.0) -> Line:
        """Stand still at (x, y, θ) from mission time `t`."""
        return cls(x, y, 1.0, 0.0, 0.0, theta, 0.0, Profile(t, 0.0, 0.0, (), ()))

    @classmethod
    def between(
        cls,
        p0: tuple[float, float],
        p1: tuple[float, float],
        theta: float,
        limits: profiles.Limits,
        t0: float,
    ) -> Line:
        """From rest at `p0` straight to rest at `p1` [m], heading held at `theta`,
        time-optimal at `limits` from mission time `t0` (a robot without a mission making
        room for one that has)."""
        dx, dy = p1[0] - p0[0], p1[1] - p0[1]
        length = math.hypot(dx, dy)
        if length < 1e-9:
            return cls.hold(p0[0], p0[1], theta, t0)
        prof = profiles.min_time(0.0, 0.0, length, limits, t0)
        return cls(p0[0], p0[1], dx / length, dy / length, length, theta, 0.0, prof)

    @classmethod
    def along(cls, lp: LegPlan, profile: Profile) -> Line:
        """Leg `lp`, driven with `profile`; the heading turns from the leg's start pose to
        its end pose in proportion to the distance."""
        dth = math.atan2(
            math.sin(lp.end.theta - lp.start.theta), math.cos(lp.end.theta - lp.start.theta)
        )
        return cls(
            lp.start.x,
            lp.start.y,
            math.cos(lp.heading_rad),
            math.sin(lp.heading_rad),
            lp.distance_m,
            lp.start.theta,
            dth,
            profile,
        )

    @classmethod
    def offset(
        cls,
        lp: LegPlan,
        s0: float,
        e0: float,
        s1: float,
        e1: float,
        theta: float,
        limits: profiles.Limits,
        t0: float,
        v0: float = 0.0,
    ) -> Line:
        """From (s0, e0) to (s1, e1) [m] in the path frame of leg `lp` (s along it, e to its
        left), heading held at `theta`: from speed `v0` at mission time `t0` to rest at the
        end, time-optimal at `limits` (a bypass segment)."""
        c, s = math.cos(lp.heading_rad), math.sin(lp.heading_rad)
        ox, oy = lp.start.x + c * s0 - s * e0, lp.start.y + s * s0 + c * e0
        ds, de = s1 - s0, e1 - e0
        length = math.hypot(ds, de)
        ux, uy = (c * ds - s * de) / length, (s * ds + c * de) / length
        prof = profiles.min_time(0.0, v0, length, limits, t0)
        return cls(ox, oy, ux, uy, length, theta, 0.0, prof)

    @property
    def heading_rad(self) -> float:
        """[rad] direction of travel."""
        return math.atan2(self.uy, self.ux)

    def at(self, t: float) -> Reference:
        """The reference at mission time `t` [s]."""
        s, v, a = self.profile.at(t)
        k = self.dtheta / self.length if self.length > 0 else 0.0
        return Reference(
            t,
            self.ox + s * self.ux,
            self.oy + s * self.uy,
            self.theta0 + k * s,
            v * self.ux,
            v * self.uy,
            k * v,
            a * self.ux,
            a * self.uy,
            k * a,
            v,
        )


@dataclass(slots=True)
class ControlOutput:
    """What the controller commands for one period."""

    accel: tuple[float, float, float]
    """v = (ẍ, ÿ, θ̈) [m/s², m/s², rad/s²], world frame: the estimator's known input."""
    torques: model.Torques
    """u = β_θ^† v [N·m]."""


@fast_state
@dataclass(frozen=True, slots=True)
class Controller:
    """Feedback linearisation with pole placement, eq. (6), n = 2, on each output x, y, θ:
    v = Y_ref'' + a1 (Y_ref' - Y') + a0 (Y_ref - Y), then u = β_θ^† v."""

    robot: RobotParams
    a0: float  # [1/s²] position gain
    a1: float  # [1/s] velocity gain

    @classmethod
    def from_params(cls, params: ControllerParams, robot: RobotParams) -> Controller:
        a0, a1 = params.gains()
        return cls(robot, a0, a1)

    def update(self, ref: Reference, est: Sequence[float]) -> ControlOutput:
        """The command that tracks `ref` from the estimate X̂ = `est` (x, y, θ, ẋ, ẏ, θ̇);
        the heading error is taken on the circle."""
        a0, a1 = self.a0, self.a1
        eth = math.atan2(math.sin(ref.theta - est[2]), math.cos(ref.theta - est[2]))
        accel = (
            ref.ax + a1 * (ref.vx - est[3]) + a0 * (ref.x - est[0]),
            ref.ay + a1 * (ref.vy - est[4]) + a0 * (ref.y - est[1]),
            ref.alpha + a1 * (ref.omega - est[5]) + a0 * eth,
        )
        u = model.torques_for(accel[0], accel[1], accel[2], est[2], self.robot)
        return ControlOutput(accel, u)
