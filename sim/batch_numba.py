"""The kernels of `sim.batch_kernels` compiled with numba: one loop over the robots per
call, each robot's arithmetic written as the scalar code writes it.

Importing this module needs numba (an ImportError otherwise: `sim.batch` then uses the
numpy kernels). Nothing is compiled at import: each kernel compiles at its first call,
or loads from numba's on-disk cache (`cache=True`, in `__pycache__` beside this file),
which `warm` does ahead of a control loop. numba's `math.cos`, `math.sin` and
`math.atan2` are the C library's, as Python's are, and it fuses no multiply-add without
`fastmath`: the results are the scalar code's to the bit.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba
import numpy as np

from sim.batch_kernels import REF_ROWS, BoolArray, FloatArray, IntArray, KernelParams
from sim.params import SimConfig

F = TypeVar("F", bound=Callable[..., Any])


def _jit(fn: F) -> F:
    return cast(F, numba.njit(cache=True)(fn))


# ---------------------------------------------------------------------- one robot


@_jit
def _plant_one(
    x: FloatArray, u: FloatArray, i: int, dt: float, a: float, b: float, l_sum: float
) -> None:
    t1, t2, t3, t4 = u[0, i], u[1, i], u[2, i], u[3, i]
    axb = (t1 + t2 + t3 + t4) / a
    ayb = (t1 - t2 + t3 - t4) / a
    alpha = l_sum * (t1 - t2 - t3 + t4) / b
    th0, w0 = x[2, i], x[5, i]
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
    x[0, i] = x[0, i] + x[3, i] * dt + q6 * (fx0 + 2 * fx1)
    x[1, i] = x[1, i] + x[4, i] * dt + q6 * (fy0 + 2 * fy1)
    x[2, i] = th2
    x[3, i] = x[3, i] + w6 * (fx0 + 4 * fx1 + fx2)
    x[4, i] = x[4, i] + w6 * (fy0 + 4 * fy1 + fy2)
    x[5, i] = w0 + alpha * dt


@_jit
def _axis(p: FloatArray, row: int, i: int, dt: float, q: float, r: float) -> tuple[float, float]:
    """`AxisFilter.predict` then `AxisFilter.gain` on robot i's rows `row`.. of `p`."""
    p00, p01, p11 = p[row, i], p[row + 1, i], p[row + 2, i]
    dt2 = dt * dt
    n00 = p00 + 2 * dt * p01 + dt2 * p11 + q * dt2 * dt2 / 4
    n01 = p01 + dt * p11 + q * dt2 * dt / 2
    p00, p01, p11 = n00, n01, p11 + q * dt2
    s = p00 + r
    k0, k1 = p00 / s, p01 / s
    p11 -= k1 * p01
    p01 -= k0 * p01
    p00 -= k0 * p00
    p[row, i], p[row + 1, i], p[row + 2, i] = p00, p01, p11
    return k0, k1


@_jit
def _estimate_one(
    x: FloatArray,
    p: FloatArray,
    acc: FloatArray,
    y0: float,
    y1: float,
    y2: float,
    i: int,
    dt: float,
    q_xy: float,
    r_xy: float,
    q_th: float,
    r_th: float,
) -> None:
    half = 0.5 * dt * dt
    ax, ay, ath = acc[0, i], acc[1, i], acc[2, i]
    px = x[0, i] + dt * x[3, i] + half * ax
    py = x[1, i] + dt * x[4, i] + half * ay
    pth = x[2, i] + dt * x[5, i] + half * ath
    vx, vy, vth = x[3, i] + dt * ax, x[4, i] + dt * ay, x[5, i] + dt * ath
    k0, k1 = _axis(p, 0, i, dt, q_xy, r_xy)
    kt0, kt1 = _axis(p, 3, i, dt, q_th, r_th)
    ix, iy = y0 - px, y1 - py
    ith = y2 - pth
    if not -math.pi < ith <= math.pi:
        ith = math.atan2(math.sin(ith), math.cos(ith))
    x[0, i], x[1, i], x[2, i] = px + k0 * ix, py + k0 * iy, pth + kt0 * ith
    x[3, i], x[4, i], x[5, i] = vx + k1 * ix, vy + k1 * iy, vth + kt1 * ith


@_jit
def _reference_one(
    tau: float,
    line: FloatArray,
    tb: FloatArray,
    sb: FloatArray,
    vb: FloatArray,
    ab: FloatArray,
    i: int,
    ref: FloatArray,
) -> None:
    # Profile.at, its loop over the phases as written there
    if tau <= tb[i, 0]:
        s, v, a = sb[i, 0], vb[i, 0], 0.0
    else:
        j = 0
        last = tb.shape[1] - 1
        while j < last and tau >= tb[i, j + 1]:
            j += 1
        dt = tau - tb[i, j]
        a = ab[i, j]
        s = sb[i, j] + vb[i, j] * dt + 0.5 * a * dt * dt
        v = vb[i, j] + a * dt
    ox, oy, ux, uy, th0, k = line[0, i], line[1, i], line[2, i], line[3, i], line[4, i], line[5, i]
    ref[0, i] = ox + s * ux
    ref[1, i] = oy + s * uy
    ref[2, i] = th0 + k * s
    ref[3, i] = v * ux
    ref[4, i] = v * uy
    ref[5, i] = k * v
    ref[6, i] = a * ux
    ref[7, i] = a * uy
    ref[8, i] = k * a
    ref[9, i] = v


@_jit
def _control_one(
    ref: FloatArray,
    est: FloatArray,
    i: int,
    acc: FloatArray,
    u: FloatArray,
    a0: float,
    a1: float,
    a: float,
    b: float,
    l_sum: float,
) -> None:
    d_th = ref[2, i] - est[2, i]
    eth = math.atan2(math.sin(d_th), math.cos(d_th))
    ax = ref[6, i] + a1 * (ref[3, i] - est[3, i]) + a0 * (ref[0, i] - est[0, i])
    ay = ref[7, i] + a1 * (ref[4, i] - est[4, i]) + a0 * (ref[1, i] - est[1, i])
    alpha = ref[8, i] + a1 * (ref[5, i] - est[5, i]) + a0 * eth
    acc[0, i], acc[1, i], acc[2, i] = ax, ay, alpha
    # sim.model.torques_for at the estimated heading
    c, d = math.cos(est[2, i]), math.sin(est[2, i])
    fx = (c * ax + d * ay) * a / 4
    fy = (-d * ax + c * ay) * a / 4
    mz = alpha * b / (4 * l_sum)
    u[0, i] = fx + fy + mz
    u[1, i] = fx - fy - mz
    u[2, i] = fx + fy - mz
    u[3, i] = fx - fy + mz


# ---------------------------------------------------------------------- all robots


@_jit
def _sense(
    x_true: FloatArray,
    x_est: FloatArray,
    p: FloatArray,
    acc: FloatArray,
    block: FloatArray,
    index: IntArray,
    estimating: BoolArray,
    y: FloatArray,
    dt: float,
    sigma_xy: float,
    sigma_th: float,
    q_xy: float,
    r_xy: float,
    q_th: float,
    r_th: float,
) -> None:
    for i in range(x_true.shape[1]):
        k = index[i]
        index[i] = k + 1
        y0 = x_true[0, i] + block[i, k, 0] * sigma_xy
        y1 = x_true[1, i] + block[i, k, 1] * sigma_xy
        y2 = x_true[2, i] + block[i, k, 2] * sigma_th
        y[0, i], y[1, i], y[2, i] = y0, y1, y2
        if estimating[i]:
            _estimate_one(x_est, p, acc, y0, y1, y2, i, dt, q_xy, r_xy, q_th, r_th)


@_jit
def _act(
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
    dt: float,
    a0: float,
    a1: float,
    a: float,
    b: float,
    l_sum: float,
) -> None:
    for i in range(tau.shape[0]):
        _reference_one(tau[i], line, tb, sb, vb, ab, i, ref)
        _control_one(ref, x_est, i, acc, u, a0, a1, a, b, l_sum)
        track_err[i] = math.hypot(x_true[0, i] - ref[0, i], x_true[1, i] - ref[1, i])
        _plant_one(x_true, u, i, dt, a, b, l_sum)


@_jit
def _plant_all(x: FloatArray, u: FloatArray, dt: float, a: float, b: float, l_sum: float) -> None:
    for i in range(x.shape[1]):
        _plant_one(x, u, i, dt, a, b, l_sum)


@_jit
def _estimate_all(
    x: FloatArray,
    p: FloatArray,
    acc: FloatArray,
    y: FloatArray,
    dt: float,
    q_xy: float,
    r_xy: float,
    q_th: float,
    r_th: float,
) -> None:
    for i in range(x.shape[1]):
        _estimate_one(x, p, acc, y[0, i], y[1, i], y[2, i], i, dt, q_xy, r_xy, q_th, r_th)


@_jit
def _reference_all(
    tau: FloatArray,
    line: FloatArray,
    tb: FloatArray,
    sb: FloatArray,
    vb: FloatArray,
    ab: FloatArray,
    ref: FloatArray,
) -> None:
    for i in range(tau.shape[0]):
        _reference_one(tau[i], line, tb, sb, vb, ab, i, ref)


@_jit
def _control_all(
    ref: FloatArray,
    est: FloatArray,
    acc: FloatArray,
    u: FloatArray,
    a0: float,
    a1: float,
    a: float,
    b: float,
    l_sum: float,
) -> None:
    for i in range(est.shape[1]):
        _control_one(ref, est, i, acc, u, a0, a1, a, b, l_sum)


# ---------------------------------------------------------------------- the interface


def plant_step(x: FloatArray, u: FloatArray, kp: KernelParams) -> None:
    """`sim.batch_kernels.plant_step`, compiled."""
    _plant_all(x, u, kp.dt_s, kp.a, kp.b, kp.l_sum)


def estimate(
    x: FloatArray, p: FloatArray, acc: FloatArray, y: FloatArray, kp: KernelParams
) -> None:
    """`sim.batch_kernels.estimate`, compiled."""
    _estimate_all(x, p, acc, y, kp.dt_s, kp.q_xy, kp.r_xy, kp.q_th, kp.r_th)


def reference(
    tau: FloatArray,
    line: FloatArray,
    tb: FloatArray,
    sb: FloatArray,
    vb: FloatArray,
    ab: FloatArray,
) -> FloatArray:
    """`sim.batch_kernels.reference`, compiled."""
    ref = np.empty((REF_ROWS, tau.shape[0]))
    _reference_all(tau, line, tb, sb, vb, ab, ref)
    return ref


def control(ref: FloatArray, est: FloatArray, kp: KernelParams) -> tuple[FloatArray, FloatArray]:
    """`sim.batch_kernels.control`, compiled."""
    n = est.shape[1]
    acc, u = np.empty((3, n)), np.empty((4, n))
    _control_all(ref, est, acc, u, kp.a0, kp.a1, kp.a, kp.b, kp.l_sum)
    return acc, u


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
    """Measure every robot (its next noise row, `index` moved on) into `y` (3, N), then
    step the estimate of those `estimating`: `sim.batch_kernels` measure + estimate."""
    _sense(
        x_true, x_est, p, acc, block, index, estimating, y,
        kp.dt_s, kp.sigma_xy_m, kp.sigma_theta_rad, kp.q_xy, kp.r_xy, kp.q_th, kp.r_th,
    )  # fmt: skip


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
    """Reference, control and plant of every robot in one loop, into `ref`, `acc`, `u`,
    `track_err` and `x_true`: `sim.batch_kernels` reference + control + plant_step."""
    _act(
        tau, line, tb, sb, vb, ab, x_est, x_true, ref, acc, u, track_err,
        kp.dt_s, kp.a0, kp.a1, kp.a, kp.b, kp.l_sum,
    )  # fmt: skip


def warm() -> None:
    """Compile (or load from the cache) every kernel on a batch of one robot."""
    kp = KernelParams.of(SimConfig())
    x = np.zeros((6, 1))
    x_est = np.zeros((6, 1))
    p = np.ones((6, 1))
    acc = np.zeros((3, 1))
    u = np.zeros((4, 1))
    y = np.zeros((3, 1))
    tb = np.array([[0.0, np.inf]])
    sb = np.zeros((1, 2))
    vb = np.zeros((1, 2))
    ab = np.zeros((1, 2))
    line = np.zeros((6, 1))
    tau = np.zeros(1)
    block = np.zeros((1, 1, 3))
    index = np.zeros(1, dtype=np.int64)
    sense(x, x_est, p, acc, block, index, np.ones(1, dtype=np.bool_), y, kp)
    ref = np.empty((REF_ROWS, 1))
    act(tau, line, tb, sb, vb, ab, x_est, x, ref, acc, u, np.empty(1), kp)
    plant_step(x, u, kp)
    estimate(x_est, p, acc, y, kp)
    control(reference(tau, line, tb, sb, vb, ab), x_est, kp)
