"""The same 1-D profiles computed by ruckig, one segment at a time.

Ruckig's limits are per axis, so it plans along the path (1 DoF) and the result is
projected on x and y by the caller, exactly like the closed form. With infinite jerk it
yields the same trapezoids; a finite jerk gives smoother motion (`jerk_mps3`). Ruckig's
waypoint feature calls a cloud service and is never used here.
"""

from __future__ import annotations

import math

from ruckig import InputParameter, Result, Ruckig, Trajectory

from sim.profiles import InfeasibleError, Limits, Profile

# Ruckig refuses durations beyond about 7000 s (its duration discretisation overflows).
MAX_DURATION_S = 7000.0


class RuckigError(ValueError):
    """Ruckig could not compute a profile; the message says for which input."""


def _calculate(
    s0: float,
    v0: float,
    length_m: float,
    lim: Limits,
    minimum_duration_s: float | None,
    jerk_mps3: float,
) -> Trajectory:
    if minimum_duration_s is not None and minimum_duration_s > MAX_DURATION_S:
        raise RuckigError(
            f"a duration of {minimum_duration_s:.0f} s is over ruckig's limit of "
            f"{MAX_DURATION_S:.0f} s; split the leg"
        )
    inp = InputParameter(1)
    inp.current_position = [s0]
    inp.current_velocity = [max(v0, 0.0)]
    inp.current_acceleration = [0.0]
    inp.target_position = [length_m]
    inp.target_velocity = [0.0]
    inp.target_acceleration = [0.0]
    inp.max_velocity = [lim.v_mps]
    inp.max_acceleration = [lim.a_mps2]
    inp.min_acceleration = [-lim.d_mps2]
    inp.max_jerk = [jerk_mps3]
    if minimum_duration_s is not None:
        inp.minimum_duration = minimum_duration_s
    trajectory = Trajectory(1)
    try:
        result = Ruckig(1).calculate(inp, trajectory)
    except ValueError as exc:  # ruckig raises on an error code its enum does not list
        raise RuckigError(
            f"ruckig failed for {length_m - s0:.3f} m from {v0:.3f} m/s: {exc}"
        ) from exc
    if result not in (Result.Working, Result.Finished):
        raise RuckigError(
            f"ruckig returned {result.name} for {length_m - s0:.3f} m from {v0:.3f} m/s"
        )
    return trajectory


def _to_profile(trajectory: Trajectory, t0: float) -> Profile:
    """Infinite-jerk trajectories are piecewise constant acceleration: read the phases."""
    prof = trajectory.profiles[0][0]
    durations, accels = [], []
    for dt, v_a, v_b in zip(prof.t, prof.v[:-1], prof.v[1:], strict=True):
        if dt > 1e-9:
            durations.append(dt)
            accels.append((v_b - v_a) / dt)
    return Profile(t0, prof.p[0], prof.v[0], tuple(durations), tuple(accels))


def rest_to_rest(length_m: float, duration_s: float, lim: Limits, t0: float = 0.0) -> Profile:
    """Ruckig's rest-to-rest profile of exactly `duration_s` (lowest cruise speed)."""
    trajectory = _calculate(0.0, 0.0, length_m, lim, None, math.inf)
    if duration_s < trajectory.duration - 1e-9:
        raise InfeasibleError(
            f"{length_m:.2f} m need at least {trajectory.duration:.2f} s within the limits; "
            f"{duration_s:.2f} s was planned",
            trajectory.duration,
        )
    return _to_profile(_calculate(0.0, 0.0, length_m, lim, duration_s, math.inf), t0)


def min_time(s0: float, v0: float, length_m: float, lim: Limits, t0: float = 0.0) -> Profile:
    return _to_profile(_calculate(s0, v0, length_m, lim, None, math.inf), t0)


def fit_duration(
    s0: float, v0: float, length_m: float, duration_s: float, lim: Limits, t0: float = 0.0
) -> Profile:
    fastest = _calculate(s0, v0, length_m, lim, None, math.inf)
    if duration_s < fastest.duration - 1e-9:
        raise InfeasibleError(
            f"{length_m - s0:.2f} m from {v0:.2f} m/s need at least {fastest.duration:.2f} s; "
            f"{duration_s:.2f} s remain",
            fastest.duration,
        )
    return _to_profile(_calculate(s0, v0, length_m, lim, duration_s, math.inf), t0)


def smooth(
    s0: float,
    v0: float,
    length_m: float,
    lim: Limits,
    jerk_mps3: float,
    duration_s: float | None = None,
) -> Trajectory:
    """A finite-jerk trajectory (smoother motion); sample it with `Trajectory.at_time`."""
    if not (math.isfinite(jerk_mps3) and jerk_mps3 > 0):
        raise ValueError(f"jerk_mps3 must be a positive finite number, got {jerk_mps3!r}")
    return _calculate(s0, v0, length_m, lim, duration_s, jerk_mps3)
