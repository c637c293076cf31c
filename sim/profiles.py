"""1-D velocity profiles along a straight segment: planned, minimum-time, catch-up, stop.

Every profile is piecewise constant acceleration (infinite jerk), the paper's trapezoids.
Positions are along the segment [m], from its start; times are absolute sim seconds.
The same profiles can be computed by ruckig (`sim.ruckig_profiles`); tests cross-check the
two.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from sim.pickling import fast_state

EPS_T = 1e-9  # [s] durations below this are dropped
EPS_S = 1e-9  # [m]


@fast_state
@dataclass(frozen=True, slots=True)
class Limits:
    """Kinematic limits along a path."""

    v_mps: float  # [m/s] speed
    a_mps2: float  # [m/s²] acceleration
    d_mps2: float  # [m/s²] deceleration (a positive number)

    def validate(self) -> None:
        for name in ("v_mps", "a_mps2", "d_mps2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"limit {name} must be a positive finite number, got {value!r}")


REC = Limits(v_mps=1.36, a_mps2=0.35, d_mps2=0.35)
"""The paper's recommended limits: every planned profile stays within them."""
MAX = Limits(v_mps=1.8, a_mps2=0.5, d_mps2=0.5)
"""The paper's maximum allowed limits: used only to recover a delay."""


class InfeasibleError(ValueError):
    """A profile cannot meet its time: `needed_s` is the least time that would do."""

    def __init__(self, message: str, needed_s: float) -> None:
        super().__init__(message)
        self.needed_s = needed_s


@fast_state
@dataclass(frozen=True, slots=True)
class Profile:
    """Piecewise-constant acceleration motion along a segment.

    Starts at absolute time `t0` at position `s0` with speed `v0`; phase i lasts
    `durations[i]` seconds at acceleration `accels[i]`. Before `t0` it holds its start,
    after its end it continues at its final speed (zero for every profile that ends at rest).
    """

    t0: float  # [s]
    s0: float  # [m]
    v0: float  # [m/s]
    durations: tuple[float, ...]  # [s]
    accels: tuple[float, ...]  # [m/s²]
    _tb: tuple[float, ...] = field(init=False, repr=False, compare=False)
    _sb: tuple[float, ...] = field(init=False, repr=False, compare=False)
    _vb: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        tb, sb, vb = [self.t0], [self.s0], [self.v0]
        for dt, a in zip(self.durations, self.accels, strict=True):
            v = vb[-1]
            sb.append(sb[-1] + v * dt + 0.5 * a * dt * dt)
            vb.append(v + a * dt)
            tb.append(tb[-1] + dt)
        object.__setattr__(self, "_tb", tuple(tb))
        object.__setattr__(self, "_sb", tuple(sb))
        object.__setattr__(self, "_vb", tuple(vb))

    @property
    def t_end(self) -> float:
        """[s] absolute time at which the last phase ends."""
        return self._tb[-1]

    @property
    def s_end(self) -> float:
        """[m] position at the end."""
        return self._sb[-1]

    @property
    def v_end(self) -> float:
        """[m/s] speed at the end."""
        return self._vb[-1]

    @property
    def duration(self) -> float:
        return self._tb[-1] - self.t0

    @property
    def v_peak(self) -> float:
        """[m/s] the highest speed reached."""
        return max(self._vb)

    @property
    def boundaries(self) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
        """Phase boundary times, positions and speeds, each of length len(durations) + 1."""
        return self._tb, self._sb, self._vb

    def at(self, t: float) -> tuple[float, float, float]:
        """Position [m], speed [m/s] and acceleration [m/s²] at absolute time `t`."""
        tb = self._tb
        if t <= tb[0]:
            return self.s0, self.v0, 0.0
        for i, a in enumerate(self.accels):
            if t < tb[i + 1]:
                dt = t - tb[i]
                v = self._vb[i]
                return self._sb[i] + v * dt + 0.5 * a * dt * dt, v + a * dt, a
        dt = t - tb[-1]
        return self._sb[-1] + self._vb[-1] * dt, self._vb[-1], 0.0

    def time_at(self, s: float) -> float:
        """The first absolute time at which the profile reaches position `s` (inf if never)."""
        sb, vb, tb = self._sb, self._vb, self._tb
        if s <= sb[0]:
            return tb[0]
        for i, a in enumerate(self.accels):
            if s <= sb[i + 1] + EPS_S:
                ds, v = s - sb[i], vb[i]
                if abs(a) < 1e-12:
                    return tb[i] + (ds / v if v > 0 else 0.0)
                disc = max(v * v + 2 * a * ds, 0.0)
                return tb[i] + (math.sqrt(disc) - v) / a
        if vb[-1] > 0:
            return tb[-1] + (s - sb[-1]) / vb[-1]
        return math.inf

    def shifted(self, dt: float) -> Profile:
        """The same motion, `dt` seconds later."""
        return Profile(self.t0 + dt, self.s0, self.v0, self.durations, self.accels)


def _profile(t0: float, s0: float, v0: float, phases: list[tuple[float, float]]) -> Profile:
    kept = [(dt, a) for dt, a in phases if dt > EPS_T]
    return Profile(t0, s0, v0, tuple(dt for dt, _ in kept), tuple(a for _, a in kept))


def _k(lim: Limits) -> float:
    """Distance per squared peak speed of an accelerate-then-decelerate pair [s²/m]."""
    return 0.5 / lim.a_mps2 + 0.5 / lim.d_mps2


def t_min(length_m: float, lim: Limits) -> float:
    """[s] least time to drive `length_m` rest to rest within `lim`."""
    if length_m <= 0:
        return 0.0
    v, a, d = lim.v_mps, lim.a_mps2, lim.d_mps2
    if length_m >= _k(lim) * v * v:  # reaches the speed limit: trapezoid
        return v / a + v / d + (length_m - _k(lim) * v * v) / v
    vp = math.sqrt(length_m / _k(lim))  # triangle
    return vp / a + vp / d


def rest_to_rest(length_m: float, duration_s: float, lim: Limits, t0: float = 0.0) -> Profile:
    """The planned profile: rest to rest in exactly `duration_s`, accelerating at `a`,
    decelerating at `d`, with the lowest cruise speed that does it."""
    if length_m <= EPS_S:
        return _profile(t0, 0.0, 0.0, [(duration_s, 0.0)])
    needed = t_min(length_m, lim)
    if duration_s < needed - 1e-9:
        raise InfeasibleError(
            f"{length_m:.2f} m need at least {needed:.2f} s within the limits; "
            f"{duration_s:.2f} s was planned",
            needed,
        )
    k = _k(lim)
    disc = max(duration_s * duration_s - 4 * k * length_m, 0.0)
    vc = min((duration_s - math.sqrt(disc)) / (2 * k), lim.v_mps)
    ta, td = vc / lim.a_mps2, vc / lim.d_mps2
    tc = max(duration_s - ta - td, 0.0)
    return _profile(t0, 0.0, 0.0, [(ta, lim.a_mps2), (tc, 0.0), (td, -lim.d_mps2)])


def min_time_s(s0: float, v0: float, length_m: float, lim: Limits) -> float:
    """[s] least time from (s0, v0) to rest at `length_m`: the duration of `min_time`."""
    v0 = max(v0, 0.0)
    dist = max(length_m - s0, 0.0)
    a, d, vm = lim.a_mps2, lim.d_mps2, lim.v_mps
    if v0 * v0 >= 2 * d * dist:  # cannot stop in time at d: brake as needed
        return 2 * dist / v0 if v0 > 0 else 0.0
    if v0 > vm:
        return (v0 - vm) / d + (dist - v0 * v0 / (2 * d)) / vm + vm / d
    k = _k(lim)
    vp2 = (dist + v0 * v0 / (2 * a)) / k
    if vp2 <= vm * vm:
        vp = math.sqrt(vp2)
        return (vp - v0) / a + vp / d
    return (vm - v0) / a + (dist + v0 * v0 / (2 * a) - k * vm * vm) / vm + vm / d


def min_time(s0: float, v0: float, length_m: float, lim: Limits, t0: float = 0.0) -> Profile:
    """The fastest motion from (s0, v0) to rest at `length_m` within `lim`.

    If the robot cannot stop by `length_m` at `d`, it brakes at the deceleration that
    stops it there (the only case that exceeds a limit; callers avoid it).
    """
    v0 = max(v0, 0.0)
    dist = max(length_m - s0, 0.0)
    a, d, vm = lim.a_mps2, lim.d_mps2, lim.v_mps
    if v0 * v0 >= 2 * d * dist:
        if v0 <= 0:
            return _profile(t0, s0, 0.0, [])
        dec = v0 * v0 / (2 * dist) if dist > EPS_S else d
        return _profile(t0, s0, v0, [(v0 / dec, -dec)])
    if v0 > vm:
        tc = (dist - v0 * v0 / (2 * d)) / vm
        return _profile(t0, s0, v0, [((v0 - vm) / d, -d), (tc, 0.0), (vm / d, -d)])
    k = _k(lim)
    vp2 = (dist + v0 * v0 / (2 * a)) / k
    if vp2 <= vm * vm:
        vp = math.sqrt(vp2)
        return _profile(t0, s0, v0, [((vp - v0) / a, a), (vp / d, -d)])
    tc = (dist + v0 * v0 / (2 * a) - k * vm * vm) / vm
    return _profile(t0, s0, v0, [((vm - v0) / a, a), (tc, 0.0), (vm / d, -d)])


def fit_duration(
    s0: float, v0: float, length_m: float, duration_s: float, lim: Limits, t0: float = 0.0
) -> Profile:
    """From (s0, v0) to rest at `length_m` in exactly `duration_s`, with the lowest peak
    speed that does it (the `deadline` policy). Raises InfeasibleError when even the
    minimum-time profile is too slow."""
    v0 = max(v0, 0.0)
    dist = max(length_m - s0, 0.0)
    needed = min_time_s(s0, v0, length_m, lim)
    if duration_s < needed - 1e-9:
        raise InfeasibleError(
            f"{dist:.2f} m from {v0:.2f} m/s need at least {needed:.2f} s; "
            f"{duration_s:.2f} s remain",
            needed,
        )
    if duration_s <= needed + 1e-9:
        return min_time(s0, v0, length_m, lim, t0)
    a, d, T = lim.a_mps2, lim.d_mps2, duration_s
    k = _k(lim)
    # accelerate from v0 to vp, cruise, decelerate to rest: k vp² - (T + v0/a) vp + c = 0
    b = T + v0 / a
    c = dist + v0 * v0 / (2 * a)
    disc = b * b - 4 * k * c
    if disc >= 0:
        vp = (b - math.sqrt(disc)) / (2 * k)
        if vp >= v0 - 1e-12:
            ta, td = (vp - v0) / a, vp / d
            return _profile(t0, s0, v0, [(ta, a), (max(T - ta - td, 0.0), 0.0), (td, -d)])
    # already faster than needed: decelerate to vp, cruise, decelerate to rest
    vp = (dist - v0 * v0 / (2 * d)) / (T - v0 / d)
    vp = min(max(vp, 0.0), v0)
    t1, t3 = (v0 - vp) / d, vp / d
    t2 = (dist - (v0 * v0 - vp * vp) / (2 * d) - vp * vp / (2 * d)) / vp if vp > 0 else 0.0
    hold = max(T - t1 - t2 - t3, 0.0)  # only when vp is 0: stop early and wait
    return _profile(t0, s0, v0, [(t1, -d), (t2, 0.0), (t3, -d), (hold, 0.0)])


def stop_at(
    s0: float, v0: float, s_stop: float, lim: Limits, t0: float, brake_mps2: float
) -> Profile:
    """The approach to a stop point: the fastest motion from (s0, v0) to rest at `s_stop`
    within `lim` (it speeds up when the stop point is far, brakes when it is near, and never
    passes it); when `s_stop` is closer than the stopping distance at `d`, it brakes at
    the deceleration that stops it there, up to `brake_mps2` (then it may overrun)."""
    v0 = max(v0, 0.0)
    dist = s_stop - s0
    d = lim.d_mps2
    if v0 * v0 < 2 * d * dist:
        return min_time(s0, v0, s_stop, lim, t0)
    if v0 <= 1e-9:
        return _profile(t0, s0, 0.0, [])
    dec = v0 * v0 / (2 * dist) if dist > EPS_S else brake_mps2
    dec = min(max(dec, d), brake_mps2)
    return _profile(t0, s0, v0, [(v0 / dec, -dec)])


def _remainder(plan: Profile, t0: float) -> Profile:
    """`plan` from `t0` on, as a profile that starts there."""
    tb, _, _ = plan.boundaries
    s0, v0, _ = plan.at(t0)
    phases = []
    for i, acc in enumerate(plan.accels):
        if tb[i + 1] > t0:
            phases.append((tb[i + 1] - max(tb[i], t0), acc))
    return _profile(t0, s0, v0, phases)


def _cruise_window(plan: Profile) -> tuple[float, float, float] | None:
    """(start time, end time, speed) of a planned profile's cruise, or None."""
    tb, _, vb = plan.boundaries
    for i, a in enumerate(plan.accels):
        if a == 0.0 and vb[i] > 0:
            return tb[i], tb[i + 1], vb[i]
    return None


def catch_up(
    plan: Profile, s0: float, v0: float, t0: float, length_m: float, lim: Limits
) -> Profile:
    """The `asap` recovery: from (s0, v0) at t0, join the planned profile `plan` as early
    as `lim` allows, then follow it to its end.

    The robot meets the plan during its cruise: in the frame moving at the cruise speed
    this is a rest-to-rest manoeuvre with relative limits. When the plan cannot be
    joined before its cruise ends (or the leg is too short to cruise), the leg is finished
    at its planned end with the lowest peak speed; when even that is too late, as fast as
    the limits allow (the delay then carries into the next leg).
    """
    v0 = max(v0, 0.0)
    t_end = plan.t_end
    remaining = t_end - t0
    sp, vp, _ = plan.at(t0)
    if abs(sp - s0) < 1e-9 and abs(vp - v0) < 1e-9:  # on the plan: nothing to recover
        return _remainder(plan, t0)
    if min_time_s(s0, v0, length_m, lim) >= remaining - 1e-9:
        return min_time(s0, v0, length_m, lim, t0)
    window = _cruise_window(plan)
    if window is not None:
        tc1, tc2, vc = window
        s_c1 = plan.at(tc1)[0]
        gap = s_c1 + vc * (t0 - tc1) - s0  # behind the cruise line by this much [m]
        u0 = v0 - vc
        a, d = lim.a_mps2, lim.d_mps2
        um = lim.v_mps - vc
        k = _k(lim)
        need = gap + u0 * u0 / (2 * a)
        tb, _, _ = plan.boundaries
        tail = [
            (plan.durations[i], acc) for i, acc in enumerate(plan.accels) if tb[i] >= tc2 - 1e-9
        ]
        if u0 < 0 and gap < 0 and need < 0:
            # Just behind a plan that is still accelerating (a small delay): reach the
            # cruise speed exactly on the cruise line, accelerating at the rate that does
            # it (between the plan's and the max). Never ahead of the plan.
            a1 = u0 * u0 / (-2 * gap)
            t_meet = t0 - u0 / a1
            if t_meet <= tc2 + 1e-9:
                return _profile(t0, s0, v0, [(-u0 / a1, a1), (tc2 - t_meet, 0.0), *tail])
        if um > 0 and need >= 0 and gap >= u0 * abs(u0) / (2 * d) - 1e-12:
            up = math.sqrt(need / k)
            tc = 0.0
            if up > um:
                tc = (need - k * um * um) / um
                up = um
            if up >= u0 - 1e-12:
                tau = (up - u0) / a + tc + up / d
                t_meet = t0 + tau
                if t_meet <= tc2 + 1e-9:
                    phases = [((up - u0) / a, a), (tc, 0.0), (up / d, -d), (tc2 - t_meet, 0.0)]
                    return _profile(t0, s0, v0, [*phases, *tail])
    return fit_duration(s0, v0, length_m, remaining, lim, t0)
