"""The 4-MWMMR dynamic model, eq. (1)-(5): X = [x, y, θ, ẋ, ẏ, θ̇], u = four wheel torques.

The plant is integrated with classic RK4, one step per control period with the torques
held. Within a period the body-frame accelerations are constant and θ is exactly
quadratic in time, so RK4's only error comes from the rotation of the body frame: its
local error is of order |ẍ_R| (θ̇ dt)⁴ dt², below 1e-12 m per 10 ms step at the speeds
of a fab robot (θ̇ < 1 rad/s), far under the sensors' noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from sim.params import RobotParams

State = tuple[float, float, float, float, float, float]
"""X = (x [m], y [m], θ [rad], ẋ [m/s], ẏ [m/s], θ̇ [rad/s]), world frame."""
Torques = tuple[float, float, float, float]
"""u = (τ1, τ2, τ3, τ4) [N·m]."""


def body_accelerations(u: Torques, p: RobotParams) -> tuple[float, float, float]:
    """Eq. (1): (ẍ_R, ÿ_R, θ̈) in the robot frame for wheel torques u."""
    t1, t2, t3, t4 = u
    a = 2 * p.mass_kg * p.wheel_radius_m
    b = 2 * p.iz_kgm2 * p.wheel_radius_m
    l_sum = p.lx_m + p.ly_m
    return (t1 + t2 + t3 + t4) / a, (t1 - t2 + t3 - t4) / a, l_sum * (t1 - t2 - t3 + t4) / b


def beta(theta: float, p: RobotParams) -> npt.NDArray[np.float64]:
    """β_θ of eq. (5): the (3, 4) map from torques to world-frame accelerations."""
    a = 2 * p.mass_kg * p.wheel_radius_m
    b = 2 * p.iz_kgm2 * p.wheel_radius_m
    l_sum = p.lx_m + p.ly_m
    c, d = math.cos(theta), math.sin(theta)
    return np.array(
        [
            [(c - d) / a, (c + d) / a, (c - d) / a, (c + d) / a],
            [(c + d) / a, (d - c) / a, (c + d) / a, (d - c) / a],
            [l_sum / b, -l_sum / b, -l_sum / b, l_sum / b],
        ]
    )


def torques_for(ax: float, ay: float, alpha: float, theta: float, p: RobotParams) -> Torques:
    """u = β_θ^† v for the world-frame acceleration v = (ax, ay, alpha).

    The rows of β_θ are orthogonal (β_θ β_θᵀ = diag(4/a², 4/a², 4 l²/b²)), so the
    pseudo-inverse β_θᵀ (β_θ β_θᵀ)⁻¹ is closed form and β_θ β_θ^† = I exactly.
    """
    a = 2 * p.mass_kg * p.wheel_radius_m
    b = 2 * p.iz_kgm2 * p.wheel_radius_m
    l_sum = p.lx_m + p.ly_m
    c, d = math.cos(theta), math.sin(theta)
    # world-frame demand rotated into the robot frame, scaled by a/4 and b/(4l)
    fx = (c * ax + d * ay) * a / 4  # forward
    fy = (-d * ax + c * ay) * a / 4  # leftward
    mz = alpha * b / (4 * l_sum)
    return (fx + fy + mz, fx - fy - mz, fx + fy - mz, fx - fy + mz)


def derivative(x: State, acc_body: tuple[float, float, float]) -> State:
    """Ẋ = A X + B_θ u, with B_θ u written as R(θ) times the body accelerations."""
    c, s = math.cos(x[2]), math.sin(x[2])
    axb, ayb, alpha = acc_body
    return (x[3], x[4], x[5], c * axb - s * ayb, s * axb + c * ayb, alpha)


def step(x: State, u: Torques, dt: float, p: RobotParams) -> State:
    """Integrate the plant over `dt` [s] with the torques `u` held.

    This is classic RK4 written out for this system: the linear accelerations depend on
    θ alone, and θ(t) = θ0 + θ̇0 t + θ̈ t²/2 is exact, so RK4's four stages reduce to
    Simpson's rule on f(t) = R(θ(t)) a_body at t = 0, dt/2, dt (same order, same result,
    a third of the work). θ and θ̇ are integrated exactly.
    """
    axb, ayb, alpha = body_accelerations(u, p)
    th0, w0 = x[2], x[5]
    h = dt / 2
    th1 = th0 + w0 * h + 0.5 * alpha * h * h
    th2 = th0 + w0 * dt + 0.5 * alpha * dt * dt
    c0, s0 = math.cos(th0), math.sin(th0)
    c1, s1 = math.cos(th1), math.sin(th1)
    c2, s2 = math.cos(th2), math.sin(th2)
    fx0, fy0 = c0 * axb - s0 * ayb, s0 * axb + c0 * ayb
    fx1, fy1 = c1 * axb - s1 * ayb, s1 * axb + c1 * ayb
    fx2, fy2 = c2 * axb - s2 * ayb, s2 * axb + c2 * ayb
    w6, q6 = dt / 6, dt * dt / 6
    return (
        x[0] + x[3] * dt + q6 * (fx0 + 2 * fx1),
        x[1] + x[4] * dt + q6 * (fy0 + 2 * fy1),
        th2,
        x[3] + w6 * (fx0 + 4 * fx1 + fx2),
        x[4] + w6 * (fy0 + 4 * fy1 + fy2),
        w0 + alpha * dt,
    )


@dataclass(slots=True)
class Plant:
    """The robot itself: its true state X, integrated one period at a time with `step`."""

    state: State
    robot: RobotParams

    def step(self, u: Torques, dt: float) -> None:
        """Hold the torques `u` [N·m] over `dt` [s]."""
        self.state = step(self.state, u, dt, self.robot)


def step_rk4(x: State, u: Torques, dt: float, p: RobotParams) -> State:
    """Generic RK4 on `derivative`: the reference that `step` is tested against."""
    acc = body_accelerations(u, p)
    k1 = derivative(x, acc)
    x2 = tuple(xi + dt / 2 * ki for xi, ki in zip(x, k1, strict=True))
    k2 = derivative(x2, acc)  # type: ignore[arg-type]
    x3 = tuple(xi + dt / 2 * ki for xi, ki in zip(x, k2, strict=True))
    k3 = derivative(x3, acc)  # type: ignore[arg-type]
    x4 = tuple(xi + dt * ki for xi, ki in zip(x, k3, strict=True))
    k4 = derivative(x4, acc)  # type: ignore[arg-type]
    return tuple(  # type: ignore[return-value]
        xi + dt / 6 * (a + 2 * b + 2 * c + d)
        for xi, a, b, c, d in zip(x, k1, k2, k3, k4, strict=True)
    )
