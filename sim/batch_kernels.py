"""The continuous part of N robots' control period as array kernels (numpy), the batched
twin of `sim.model`, `sim.sensors` (pose noise), `sim.estimator`, `sim.control`.

Structure of arrays: component first, robot second, so that each component of all robots
is one contiguous row (`x_true[0]` is every robot's x). Every kernel writes the scalar
code's arithmetic in the scalar code's order, so that each result is the scalar one
wherever numpy's elementwise functions are the C library's: `+ - * /` always are (IEEE
754, one rounding per operation, no fused multiply-add), `np.cos` and `np.sin` are on
the machines seen, `np.arctan2` is not everywhere (numpy's SIMD loops may differ in the
last bit), and is used only where the scalar code uses `math.atan2`. `sim.batch_numba`
holds the same kernels compiled, with the C library's functions throughout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from sim.params import SimConfig

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

PLANT_ROWS = 6
"""Rows of a state X: x [m], y [m], θ [rad], ẋ [m/s], ẏ [m/s], θ̇ [rad/s], world frame."""
COV_ROWS = 6
"""Rows of the filters' covariances: P of x and y (p00, p01, p11), then P of θ."""
LINE_ROWS = 6
"""Rows of a reference line: origin x, y [m], unit direction ux, uy, heading θ0 [rad] at
the origin, heading change per metre k [rad/m] (`Line.at`'s `dtheta / length`)."""
REF_ROWS = 10
"""Rows of a reference: x, y [m], θ [rad], vx, vy [m/s], ω [rad/s], ax, ay [m/s²],
α [rad/s²], speed along the line [m/s] (the fields of `sim.control.Reference`)."""


@dataclass(frozen=True, slots=True)
class KernelParams:
    """The scalars the kernels share, computed as the scalar code computes them."""

    dt_s: float  # [s] control period
    a: float  # [kg·m] 2 m R_w: eq. (1)'s linear scale
    b: float  # [kg·m³] 2 I_z R_w: eq. (1)'s angular scale
    l_sum: float  # [m] l_x + l_y
    a0: float  # [1/s²] position gain of eq. (6)
    a1: float  # [1/s] velocity gain of eq. (6)
    sigma_xy_m: float  # [m] positioning noise, per axis
    sigma_theta_rad: float  # [rad] gyroscope noise
    q_xy: float  # [(m/s²)²] the x and y filters' process noise
    r_xy: float  # [m²] their measurement noise
    q_th: float  # [(rad/s²)²] the heading filter's process noise
    r_th: float  # [rad²] its measurement noise

    @classmethod
    def of(cls, config: SimConfig) -> KernelParams:
        """From `config`, with the same expressions as `model`, `Controller` and
        `Estimator.start` (so that the values are the same to the bit)."""
        p = config.robot
        a0, a1 = config.controller.gains()
        s = config.sensors
        accel_sigma = config.controller.accel_process_sigma
        return cls(
            dt_s=config.dt_s,
            a=2 * p.mass_kg * p.wheel_radius_m,
            b=2 * p.iz_kgm2 * p.wheel_radius_m,
            l_sum=p.lx_m + p.ly_m,
            a0=a0,
            a1=a1,
            sigma_xy_m=s.sigma_xy_m,
            sigma_theta_rad=s.sigma_theta_rad,
            q_xy=accel_sigma**2,
            r_xy=s.sigma_xy_m**2,
            q_th=(accel_sigma / 2) ** 2,
            r_th=s.sigma_theta_rad**2,
        )


# ---------------------------------------------------------------------- plant


def plant_step(x: FloatArray, u: FloatArray, kp: KernelParams) -> None:
    """`sim.model.step` for every robot, in place: `x` (6, N) the true states, `u` (4, N)
    the wheel torques [N·m] held over `kp.dt_s`."""
    dt = kp.dt_s
    a, b, l_sum = kp.a, kp.b, kp.l_sum
    t1, t2, t3, t4 = u[0], u[1], u[2], u[3]
    axb = (t1 + t2 + t3 + t4) / a
    ayb = (t1 - t2 + t3 - t4) / a
    alpha = l_sum * (t1 - t2 - t3 + t4) / b
    th0, w0 = x[2], x[5]
    h = dt / 2
    th1 = th0 + w0 * h + 0.5 * alpha * h * h
    th2 = th0 + w0 * dt + 0.5 * alpha * dt * dt
    c0, s0 = np.cos(th0), np.sin(th0)
    c1, s1 = np.cos(th1), np.sin(th1)
    c2, s2 = np.cos(th2), np.sin(th2)
    fx0, fy0 = c0 * axb - s0 * ayb, s0 * axb + c0 * ayb
    fx1, fy1 = c1 * axb - s1 * ayb, s1 * axb + c1 * ayb
    fx2, fy2 = c2 * axb - s2 * ayb, s2 * axb + c2 * ayb
    w6, q6 = dt / 6, dt * dt / 6
    x[0] = x[0] + x[3] * dt + q6 * (fx0 + 2 * fx1)
    x[1] = x[1] + x[4] * dt + q6 * (fy0 + 2 * fy1)
    x[3] = x[3] + w6 * (fx0 + 4 * fx1 + fx2)
    x[4] = x[4] + w6 * (fy0 + 4 * fy1 + fy2)
    x[5] = w0 + alpha * dt
    x[2] = th2  # last: th0 and w0 are views of rows 2 and 5


# ---------------------------------------------------------------------- sensors


def measure(x: FloatArray, noise: FloatArray, kp: KernelParams) -> FloatArray:
    """`Sensors.measure`: y = C X + w, (3, N), from the true states `x` (6, N) and each
    robot's three standard normal draws `noise` (N, 3) for this period."""
    y = np.empty((3, x.shape[1]))
    y[0] = x[0] + noise[:, 0] * kp.sigma_xy_m
    y[1] = x[1] + noise[:, 1] * kp.sigma_xy_m
    y[2] = x[2] + noise[:, 2] * kp.sigma_theta_rad
    return y


def take_noise(block: FloatArray, index: IntArray) -> FloatArray:
    """Each robot's next row of its noise block, (N, 3), and its index moved on:
    `block` (N, B, 3), `index` (N,) below B (refilled by the caller beforehand)."""
    rows = block[np.arange(block.shape[0]), index]
    index += 1
    return rows


# ---------------------------------------------------------------------- estimator


def _axis_predict(p: FloatArray, row: int, q: float, dt: float) -> None:
    """`AxisFilter.predict` on the covariance rows `row`..`row + 2` of `p`."""
    p00, p01, p11 = p[row], p[row + 1], p[row + 2]
    dt2 = dt * dt
    n00 = p00 + 2 * dt * p01 + dt2 * p11 + q * dt2 * dt2 / 4
    n01 = p01 + dt * p11 + q * dt2 * dt / 2
    p[row + 2] = p11 + q * dt2
    p[row], p[row + 1] = n00, n01


def _axis_gain(p: FloatArray, row: int, r: float) -> tuple[FloatArray, FloatArray]:
    """`AxisFilter.gain`: the gains (k0, k1), and P updated in place."""
    p00, p01 = p[row], p[row + 1]
    s = p00 + r
    k0, k1 = p00 / s, p01 / s
    p[row + 2] = p[row + 2] - k1 * p01
    p[row + 1] = p01 - k0 * p01
    p[row] = p00 - k0 * p00
    return k0, k1


def estimate(
    x: FloatArray, p: FloatArray, acc: FloatArray, y: FloatArray, kp: KernelParams
) -> None:
    """`Estimator.step` for every robot, in place: the estimates `x` (6, N) and the
    covariances `p` (`COV_ROWS`, N) predicted with the commanded accelerations `acc`
    (3, N) and corrected with the measurements `y` (3, N)."""
    dt = kp.dt_s
    half = 0.5 * dt * dt
    ax, ay, ath = acc[0], acc[1], acc[2]
    px = x[0] + dt * x[3] + half * ax
    py = x[1] + dt * x[4] + half * ay
    pth = x[2] + dt * x[5] + half * ath
    vx, vy, vth = x[3] + dt * ax, x[4] + dt * ay, x[5] + dt * ath
    _axis_predict(p, 0, kp.q_xy, dt)
    _axis_predict(p, 3, kp.q_th, dt)
    k0, k1 = _axis_gain(p, 0, kp.r_xy)
    kt0, kt1 = _axis_gain(p, 3, kp.r_th)
    ix, iy = y[0] - px, y[1] - py
    ith = y[2] - pth
    off = ~((-math.pi < ith) & (ith <= math.pi))
    if off.any():  # heading: innovate on the circle (rare: the C library's atan2)
        for i in np.flatnonzero(off).tolist():
            e = float(ith[i])
            ith[i] = math.atan2(math.sin(e), math.cos(e))
    x[0], x[1], x[2] = px + k0 * ix, py + k0 * iy, pth + kt0 * ith
    x[3], x[4], x[5] = vx + k1 * ix, vy + k1 * iy, vth + kt1 * ith


# ---------------------------------------------------------------------- reference


def reference(
    tau: FloatArray,
    line: FloatArray,
    tb: FloatArray,
    sb: FloatArray,
    vb: FloatArray,
    ab: FloatArray,
) -> FloatArray:
    """`Line.at` for every robot: its reference (`REF_ROWS`, N) at its mission time
    `tau` (N,) [s], from its line (`LINE_ROWS`, N) and its profile's phases, each (N, K):
    start time [s], position [m], speed [m/s] and acceleration [m/s²] of each phase,
    the phase after the last one at zero acceleration and every unused phase starting
    at +inf (`pack_profile`)."""
    n = tau.shape[0]
    # the phase each robot is in: the scalar loop's first i with t < tb[i + 1]
    j = np.count_nonzero(tau[:, None] >= tb[:, 1:], axis=1)
    rows = np.arange(n)
    t0, s0, v0 = tb[:, 0], sb[:, 0], vb[:, 0]
    dt = tau - tb[rows, j]
    v_ph, a = vb[rows, j], ab[rows, j]
    before = tau <= t0
    s = np.where(before, s0, sb[rows, j] + v_ph * dt + 0.5 * a * dt * dt)
    v = np.where(before, v0, v_ph + a * dt)
    a = np.where(before, 0.0, a)
    ox, oy, ux, uy, th0, k = line[0], line[1], line[2], line[3], line[4], line[5]
    ref = np.empty((REF_ROWS, n))
    ref[0] = ox + s * ux
    ref[1] = oy + s * uy
    ref[2] = th0 + k * s
    ref[3] = v * ux
    ref[4] = v * uy
    ref[5] = k * v
    ref[6] = a * ux
    ref[7] = a * uy
    ref[8] = k * a
    ref[9] = v
    return ref


# ---------------------------------------------------------------------- controller


def control(ref: FloatArray, est: FloatArray, kp: KernelParams) -> tuple[FloatArray, FloatArray]:
    """`Controller.update` for every robot: (v (3, N) the world-frame accelerations eq. (6)
    commands, u (4, N) the torques β_θ^† v [N·m]) tracking `ref` (`REF_ROWS`, N) from the
    estimates `est` (6, N)."""
    a0, a1 = kp.a0, kp.a1
    d_th = ref[2] - est[2]
    eth = np.arctan2(np.sin(d_th), np.cos(d_th))
    acc = np.empty((3, est.shape[1]))
    acc[0] = ref[6] + a1 * (ref[3] - est[3]) + a0 * (ref[0] - est[0])
    acc[1] = ref[7] + a1 * (ref[4] - est[4]) + a0 * (ref[1] - est[1])
    acc[2] = ref[8] + a1 * (ref[5] - est[5]) + a0 * eth
    return acc, torques_for(acc, est[2], kp)


def torques_for(acc: FloatArray, theta: FloatArray, kp: KernelParams) -> FloatArray:
    """`sim.model.torques_for`: u = β_θ^† v, (4, N) [N·m], for the world-frame
    accelerations `acc` (3, N) at headings `theta` (N,) [rad]."""
    a, b = kp.a, kp.b
    c, d = np.cos(theta), np.sin(theta)
    ax, ay = acc[0], acc[1]
    fx = (c * ax + d * ay) * a / 4
    fy = (-d * ax + c * ay) * a / 4
    mz = acc[2] * b / (4 * kp.l_sum)
    u = np.empty((4, theta.shape[0]))
    u[0] = fx + fy + mz
    u[1] = fx - fy - mz
    u[2] = fx + fy - mz
    u[3] = fx - fy + mz
    return u


# ---------------------------------------------------------------------- a period


def sense(
    x_true: FloatArray,
    x_est: FloatArray,
    p: FloatArray,
    acc: FloatArray,
    block: FloatArray,
    index: IntArray,
    estimating: BoolArray,
    y: FloatArray,
    kp: KernelParams,
) -> None:
    """The first half of a period, in place: every robot measured from its true state
    `x_true` (6, N) with its next noise row (`block` (N, B, 3), `index` (N,) moved on)
    into `y` (3, N), then the estimates `x_est` (6, N) and covariances `p` stepped with
    the last commanded accelerations `acc` (3, N) where `estimating` (N,) (from a
    robot's second period on, as `RobotSim.step` does)."""
    y[:] = measure(x_true, take_noise(block, index), kp)
    if estimating.all():
        estimate(x_est, p, acc, y, kp)
    elif estimating.any():
        idx = np.flatnonzero(estimating)
        x_sub, p_sub = x_est[:, idx], p[:, idx]
        estimate(x_sub, p_sub, acc[:, idx], y[:, idx], kp)
        x_est[:, idx], p[:, idx] = x_sub, p_sub


def act(
    tau: FloatArray,
    line: FloatArray,
    tb: FloatArray,
    sb: FloatArray,
    vb: FloatArray,
    ab: FloatArray,
    x_est: FloatArray,
    x_true: FloatArray,
    ref: FloatArray,
    acc: FloatArray,
    u: FloatArray,
    track_err: FloatArray,
    kp: KernelParams,
) -> None:
    """The second half of a period, in place: each robot's reference `ref` at its
    mission time `tau` (N,) [s], the commands `acc` (3, N) and `u` (4, N) from the
    estimates `x_est`, the distance `track_err` (N,) [m] of the true position from the
    reference, then the plant `x_true` (6, N) over the period."""
    ref[:] = reference(tau, line, tb, sb, vb, ab)
    acc[:], u[:] = control(ref, x_est, kp)
    track_err[:] = np.hypot(x_true[0] - ref[0], x_true[1] - ref[1])
    plant_step(x_true, u, kp)
