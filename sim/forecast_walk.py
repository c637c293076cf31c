"""The forecast's walk: every draw of one mission, leg by leg, through the obstacles it
meets, with the navigator's arithmetic and without the dynamics (`sim.forecast` draws the
obstacles and reads the result).

A bypass is walked in its three stages, as the navigator drives it: aside, forward past
the obstacle (its pass point moves on when the lasers see more of it), back onto the path.
What steps in while it is under way changes it as it changes the real robot:
- one whose whole side is seen within `lookout.MAX_BYPASS_DEPTH_M` of the first one's near
  face is passed in the same bypass, its pass point moved past it;
- one that stands, when the robot steps back, in the way of the step back (its side seen
  only in part, or not at all) holds the robot aside until it has left and the way has
  been seen clear (`NavParams.clear_s`);
- a bypass whose pass point is the leg's waypoint waits beside it while an obstacle stands
  on it (as `sim.bypass` drives it).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from sim import lookout, profiles
from sim.params import NavParams, SimConfig
from sim.planning import LegPlan, MissionPlan
from sim.profiles import Limits

AHEAD_M = 3.0
"""[m] how far ahead of the robot's front an obstacle steps in (the paper's scenarios)."""
OBSTACLE_M = 0.8
"""[m] width and depth of an obstacle: a person with a cart (the paper's scenarios)."""
BYPASS_S = 13.1
"""[s] a bypass from rest before the obstacle to rest beside the path past it: aside, pass,
rejoin in straight lines at the recommended limits (measured with the full simulation on
a straight leg in the open; `tests/sim/test_forecast.py` keeps it true)."""
BYPASS_M = 2.8
"""[m] how far along the path a bypass ends past the point where the robot stopped."""
STEP_S = 3.5
"""[s] the step aside, and the step back, of a bypass: the lateral offset at the recommended
limits from rest to rest, and the period the line takes to end (measured as `BYPASS_S`:
from the robot going on again, held aside, to the bypass's end)."""

_STOP_V = np.linspace(0.0, 2.0, 101)  # [m/s] speeds at which the stop is tabulated
_STOP_T = np.linspace(0.0, 8.0, 161)  # [s] times after the obstacle stepped in


@dataclass(frozen=True, slots=True)
class Leg:
    """A leg cut into bins, with what the plan and the map say of each."""

    length: float
    planned_end: float
    t_bin: np.ndarray  # [s] planned time at each bin's centre
    s_bin: np.ndarray  # [m] each bin's centre along the leg
    ds_bin: np.ndarray  # [m] each bin's length
    zone_bin: tuple[str, ...]
    bypass_bin: np.ndarray  # 1: bypass there, 0: wait, -1: not seen on this leg
    half_along: float  # [m] half the chassis along the leg's heading


def fast(
    s0: np.ndarray,
    v0: np.ndarray,
    length: float,
    s: np.ndarray,
    lim: Limits,
    ends_m: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Time [s] and speed [m/s] at `s` of the fastest motion from (s0, v0) to rest at
    `length` (or at each of `ends_m`) within `lim` (a trapezoid or a triangle; infinite
    jerk, as the profiles)."""
    a, d, vm = lim.a_mps2, lim.d_mps2, lim.v_mps
    dist = np.maximum((length if ends_m is None else ends_m) - s0, 0.0)
    v0 = np.minimum(np.maximum(v0, 0.0), np.sqrt(2 * d * dist))
    vp = np.minimum(vm, np.sqrt((2 * a * d * dist + d * v0 * v0) / (a + d)))
    vp = np.maximum(vp, v0)
    x_a = (vp * vp - v0 * v0) / (2 * a)
    x_d = dist - vp * vp / (2 * d)
    x = np.clip(s - s0, 0.0, dist)
    v_acc = np.sqrt(v0 * v0 + 2 * a * np.minimum(x, x_a))
    t_acc = (v_acc - v0) / a
    t_cruise = np.where(vp > 0, np.maximum(np.minimum(x, x_d) - x_a, 0.0) / np.maximum(vp, 1e-9), 0)
    v_dec = np.sqrt(np.maximum(vp * vp - 2 * d * np.maximum(x - x_d, 0.0), 0.0))
    t_dec = (vp - v_dec) / d
    v = np.where(x <= x_a, v_acc, np.where(x <= x_d, vp, v_dec))
    return t_acc + t_cruise + t_dec, v


def _rest_to_rest_s(length_m: np.ndarray, lim: Limits) -> np.ndarray:
    """[s] the least time to drive each of `length_m` from rest to rest within `lim`."""
    d = np.maximum(length_m, 0.0)
    k = 1 / (2 * lim.a_mps2) + 1 / (2 * lim.d_mps2)  # [s^2/m] rest to rest at v: k v^2 metres
    v = lim.v_mps
    trapezoid = v / lim.a_mps2 + v / lim.d_mps2 + (d - k * v * v) / v
    triangle = np.sqrt(d / k) * (1 / lim.a_mps2 + 1 / lim.d_mps2)
    return np.asarray(np.where(d >= k * v * v, trapezoid, triangle), dtype=float)


@lru_cache(maxsize=4)
def _forward_extra_s(rec: Limits) -> float:
    """[s] what a bypass's forward stage takes beyond its least time at `rec`, such that a
    bypass of `BYPASS_M` takes `BYPASS_S` (the measured whole)."""
    return BYPASS_S - 2 * STEP_S - profiles.t_min(BYPASS_M, rec)


@lru_cache(maxsize=4)
def stop_tables(
    rec: Limits, nav: NavParams, ahead_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The braking to rest `ahead_m - protection_m` further on, from each of `_STOP_V`:
    (duration, position and speed at each of `_STOP_T`)."""
    d_stop = ahead_m - nav.protection_m
    dur = np.empty(len(_STOP_V))
    pos = np.empty((len(_STOP_V), len(_STOP_T)))
    vel = np.empty_like(pos)
    for i, v in enumerate(_STOP_V):
        p = profiles.stop_at(0.0, float(v), d_stop, rec, 0.0, nav.brake_mps2)
        dur[i] = p.duration
        for k, t in enumerate(_STOP_T):
            pos[i, k], vel[i, k], _ = p.at(float(t))
    return dur, pos, vel


def _nan(n: int) -> np.ndarray:
    return np.full(n, np.nan)


@dataclass(slots=True)
class Walk:
    """Every draw of one mission, walked leg by leg: leg j restarted from (s_r, v_r) at
    time t_r (mission time); `held`: when the robot came to the obstacle it last waited
    for (NaN when the last one was bypassed, or none was met on this leg yet).

    A draw whose last obstacle was bypassed keeps its bypass (NaN otherwise): `bp_near`
    [m] the first obstacle's near face, `bp_stop` [m] where the robot stopped before it,
    `bp_t0` [s] when the forward stage began, `bp_pass` [m] the pass point, `bp_hold` [s]
    the earliest the step back may begin (-inf: none)."""

    plan: MissionPlan
    config: SimConfig
    t_r: np.ndarray
    s_r: np.ndarray
    v_r: np.ndarray
    held: np.ndarray = field(init=False)
    bp_near: np.ndarray = field(init=False)
    bp_stop: np.ndarray = field(init=False)
    bp_t0: np.ndarray = field(init=False)
    bp_pass: np.ndarray = field(init=False)
    bp_hold: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self._clear_leg()

    def _clear_leg(self) -> None:
        n = len(self.t_r)
        self.held = _nan(n)
        self.bp_near, self.bp_stop, self.bp_t0, self.bp_pass = _nan(n), _nan(n), _nan(n), _nan(n)
        self.bp_hold = np.full(n, -np.inf)

    def _forward_s(self, r: np.ndarray) -> np.ndarray:
        """[s] how long the forward stage of draws `r`'s bypasses takes to their pass point."""
        rec = self.config.rec
        dist = self.bp_pass[r] - self.bp_stop[r]
        # a pass point moved on is driven to without stopping: at the cruise speed
        further = np.maximum(dist - BYPASS_M, 0.0) / rec.v_mps
        rest = _rest_to_rest_s(np.minimum(dist, BYPASS_M), rec)
        return np.asarray(rest + _forward_extra_s(rec) + further, dtype=float)

    def _end_bypass(self, r: np.ndarray) -> None:
        """Draws `r` end their bypass at rest on the path at its pass point: after the
        forward stage and any hold, the step back."""
        go_back = np.maximum(self.bp_t0[r] + self._forward_s(r), self.bp_hold[r])
        self.t_r[r] = go_back + STEP_S
        self.s_r[r] = self.bp_pass[r]
        self.v_r[r] = 0.0

    def _beyond_m(self, leg: Leg) -> float:
        """[m] how far past an obstacle's far face (as far as seen) a bypass's pass point
        lies: the clearance and a beam gap (what `BYPASS_M` leaves of its pass point past
        the far face with the chassis along the leg), then half the chassis."""
        nav, robot = self.config.nav, self.config.robot
        gaps = AHEAD_M - nav.protection_m + BYPASS_M - AHEAD_M - OBSTACLE_M - robot.length_m
        return gaps + leg.half_along

    def _waypoint_taken(self, leg: Leg, near: np.ndarray) -> np.ndarray:
        """Whether an obstacle whose near face is at `near` [m] stands where the robot
        would step back onto the waypoint (within the clearance of its footprint there, or
        the protection distance ahead of it: `lookout.waypoint_blocked`)."""
        nav = self.config.nav
        behind = leg.length - leg.half_along - nav.clearance_m
        ahead = leg.length + leg.half_along + nav.protection_m
        return np.asarray((near < ahead) & (near + OBSTACLE_M > behind), dtype=bool)

    def _in_bypass(
        self, leg: Leg, r: np.ndarray, s_at: np.ndarray, blocking: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Draws `r` are bypassing when an obstacle steps in with the robot `s_at` along the
        leg (its projection on the path), staying `blocking` s. Returns those it is still to
        meet (unseen from the bypass, standing past the step back), as a mask of `r`, and
        how long it stays from the bypass's end [s] (<= 0: gone by then)."""
        nav = self.config.nav
        near = s_at + AHEAD_M + leg.half_along
        far = near + OBSTACLE_M
        depth = self.bp_near[r] + lookout.MAX_BYPASS_DEPTH_M
        # when the robot was there: braking before the first one (the step aside ahead),
        # or on its way forward, from rest to the pass point of that moment
        t_fwd, _ = fast(
            self.bp_stop[r], np.zeros(len(r)), 0.0, s_at, self.config.rec, self.bp_pass[r]
        )
        t_in = np.where(s_at <= self.bp_stop[r], self.bp_t0[r] - STEP_S, self.bp_t0[r] + t_fwd)
        whole = far <= depth  # its side seen whole: the pass point moves past it
        part = ~whole & (near <= depth)  # seen up to the depth: the pass point goes that far
        # the pass point lies as far past the far face as the first one's: `_beyond_m`
        past = np.where(whole, far, depth) + self._beyond_m(leg)
        past = np.where(whole | part, np.minimum(past, leg.length), self.bp_pass[r])
        self.bp_pass[r] = np.maximum(self.bp_pass[r], past)
        reach = leg.half_along + nav.corridor_margin_m  # the step back's corridor, along the leg
        at_pass = self.bp_pass[r]
        in_way = ~whole & (near < at_pass + reach) & (far > at_pass - reach)
        in_way |= (at_pass >= leg.length - 1e-9) & self._waypoint_taken(leg, near)
        gone = t_in + blocking + nav.clear_s
        self.bp_hold[r] = np.where(in_way, np.maximum(self.bp_hold[r], gone), self.bp_hold[r])
        self._end_bypass(r)
        return ~(whole | part | in_way), t_in + blocking - self.t_r[r]

    def meet(
        self,
        j: int,
        leg: Leg,
        r: np.ndarray,
        s_at: np.ndarray,
        t_plan: np.ndarray,
        blocking: np.ndarray,
        bypass: np.ndarray,
    ) -> None:
        """Draws `r` (distinct) each meet one obstacle stepping in at `s_at` along leg j
        (planned there at `t_plan`), staying `blocking` s; bypassed where `bypass`.

        One that steps in while the robot still deals with the one before, short of where
        it went on from, joins that one: a wait lasts until both left; a bypass passes it,
        or is held aside by it (`_in_bypass`)."""
        nav = self.config.nav
        inside = s_at < self.s_r[r]
        if inside.any():
            ri, held = r[inside], self.held[r[inside]]
            waited = ~np.isnan(held)
            self.t_r[ri[waited]] = np.maximum(
                self.t_r[ri[waited]], held[waited] + blocking[inside][waited] + nav.clear_s
            )
            passing = ~waited & ~np.isnan(self.bp_near[ri])
            keep = ~inside
            if passing.any():
                at = np.flatnonzero(inside)[passing]
                later, left_s = self._in_bypass(leg, r[at], s_at[at], blocking[at])
                # met once the robot is back on the path, at rest: as if it stepped in then
                at, left_s = at[later & (left_s > 0)], left_s[later & (left_s > 0)]
                keep[at] = True
                t_plan, blocking = t_plan.copy(), blocking.copy()
                t_plan[at] = -np.inf
                blocking[at] = left_s
            r, s_at, t_plan = r[keep], s_at[keep], t_plan[keep]
            blocking, bypass = blocking[keep], bypass[keep]
        lim = self.plan.max_limits
        stop_dur, stop_pos, stop_vel = stop_tables(self.config.rec, nav, AHEAD_M)
        d_stop = AHEAD_M - nav.protection_m
        s_b = s_at
        t_fast, v_fast = fast(self.s_r[r], self.v_r[r], leg.length, s_b, lim)
        on_plan = t_plan >= self.t_r[r] + t_fast
        arrive = np.where(on_plan, t_plan, self.t_r[r] + t_fast)
        v_plan = np.interp(t_plan, *plan_speed(self.plan.legs[j]))
        v = np.where(on_plan, v_plan, v_fast)
        vi = np.clip(np.rint(v / (_STOP_V[1] - _STOP_V[0])), 0, len(_STOP_V) - 1).astype(int)
        t_stop = stop_dur[vi]
        stopped = blocking >= t_stop
        bypass = bypass & stopped  # one that leaves before the robot is at rest is not passed
        ti = np.clip(np.rint(blocking / (_STOP_T[1] - _STOP_T[0])), 0, len(_STOP_T) - 1)
        ti = ti.astype(int)
        wait_t = np.where(stopped, arrive + blocking + nav.clear_s, arrive + blocking)
        wait_s = np.where(stopped, s_b + d_stop, s_b + stop_pos[vi, ti])
        # one met after a bypass stands nearer than AHEAD_M: the robot does not go back
        wait_s = np.maximum(wait_s, self.s_r[r])
        wait_v = np.where(stopped, 0.0, stop_vel[vi, ti])
        self.t_r[r] = wait_t
        self.s_r[r] = np.minimum(wait_s, leg.length)
        self.v_r[r] = wait_v
        self.held[r] = np.where(bypass, np.nan, arrive)
        self.bp_near[r] = np.nan
        self.bp_hold[r] = -np.inf
        if bypass.any():
            rb = r[bypass]
            near = s_b[bypass] + AHEAD_M + leg.half_along
            self.bp_near[rb] = near
            self.bp_stop[rb] = self.s_r[rb]
            self.bp_t0[rb] = arrive[bypass] + t_stop[bypass] + STEP_S
            self.bp_pass[rb] = np.minimum(s_b[bypass] + d_stop + BYPASS_M, leg.length)
            on_waypoint = (self.bp_pass[rb] >= leg.length - 1e-9) & self._waypoint_taken(leg, near)
            gone = arrive[bypass] + blocking[bypass] + nav.clear_s
            self.bp_hold[rb] = np.where(on_waypoint, gone, -np.inf)
            self._end_bypass(rb)

    def end_leg(self, leg: Leg) -> None:
        """The leg ends on plan, or as soon as the max limits allow from the last restart."""
        n = len(self.t_r)
        t_end, _ = fast(
            self.s_r, self.v_r, leg.length, np.full(n, leg.length), self.plan.max_limits
        )
        self.t_r = np.maximum(leg.planned_end, self.t_r + t_end)
        self.s_r = np.zeros(n)
        self.v_r = np.zeros(n)
        self._clear_leg()


@lru_cache(maxsize=256)
def plan_speed(leg: LegPlan) -> tuple[np.ndarray, np.ndarray]:
    """The planned speed of a leg at its profile's breakpoints: (t, v) for np.interp."""
    tb, _, vb = leg.profile.boundaries
    return np.asarray(tb, dtype=float), np.asarray(vb, dtype=float)
