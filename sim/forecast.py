"""How likely a mission is to be late: Monte Carlo over the obstacles the fab's model
draws along its route, each met with the navigator's own decision for that place.

The surrogate is the method's own arithmetic without the dynamics:
- An obstacle steps in `AHEAD_M` ahead of the robot (as in the paper's scenarios). The
  robot brakes at the recommended limits to stop `protection_m` short of it (the
  navigator's `stop_at`), then does what the navigator would do at that place: bypass on
  the left or right when the map leaves room (`lookout.choose_bypass`, the same call,
  with no other laser hit), else wait.
- A wait ends when the obstacle leaves and the way has been seen clear for `clear_s`; an
  obstacle that leaves before the robot is at rest lets it go on at once at the speed it has.
  A bypass costs `BYPASS_S` once at rest and ends `BYPASS_M` further on, at rest.
- From there the robot recovers at the max limits: it reaches each place no earlier than
  its plan and no earlier than the fastest motion from where it restarted, and ends each
  leg at its planned end or, when it cannot make that, as soon as the max limits allow;
  the next leg then starts late (the delay carries on, as in `MissionRun.replan`).
The full simulation is the judge: `ontime bench --only forecast` measures how well these
forecasts are calibrated against it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from sim import lookout, profiles
from sim.fabmap import FabMap
from sim.lasers import lateral_clearances
from sim.obstacle_model import ObstacleModel
from sim.params import NavParams, SimConfig
from sim.placement import half_extents
from sim.planning import LegPlan, MissionPlan
from sim.profiles import Limits
from sim.zones import ZoneGrid

ON_TIME_TOLERANCE_S = 0.1
"""[s] a mission that ends this late or less is on time (late is more than this)."""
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
BIN_M = 1.0
"""[m] the route is cut into bins this long: at most one obstacle steps in per bin."""
DEFAULT_SAMPLES = 1000

_STOP_V = np.linspace(0.0, 2.0, 101)  # [m/s] speeds at which the stop is tabulated
_STOP_T = np.linspace(0.0, 8.0, 161)  # [s] times after the obstacle stepped in


@dataclass(frozen=True, slots=True)
class Progress:
    """Where a running mission is now: what remains of it is forecast."""

    leg: int  # 0-based index of the leg under way
    s_m: float  # [m] along it
    v_mps: float  # [m/s] speed along it
    tau_s: float  # [s] mission time now


@dataclass(frozen=True, slots=True)
class Forecast:
    p_late: float  # share of the draws that end more than ON_TIME_TOLERANCE_S late
    lateness_p50_s: float
    lateness_p90_s: float
    samples: int
    end_s: np.ndarray
    """[s] mission time at which each draw ends (for the mission queued behind this one)."""
    lateness_s: np.ndarray  # [s] each draw's lateness, >= 0

    def public(self) -> dict[str, float | int]:
        return {
            "p_late": round(self.p_late, 4),
            "lateness_p50_s": round(self.lateness_p50_s, 2),
            "lateness_p90_s": round(self.lateness_p90_s, 2),
            "samples": self.samples,
        }


@dataclass(frozen=True, slots=True)
class _Leg:
    """A leg cut into bins, with what the plan and the map say of each."""

    length: float
    planned_end: float
    t_bin: np.ndarray  # [s] planned time at each bin's centre
    s_bin: np.ndarray  # [m] each bin's centre along the leg
    ds_bin: np.ndarray  # [m] each bin's length
    zone_bin: tuple[str, ...]
    bypass_bin: np.ndarray  # 1: bypass there, 0: wait, -1: not seen on this leg


def _fast(
    s0: np.ndarray, v0: np.ndarray, length: float, s: np.ndarray, lim: Limits
) -> tuple[np.ndarray, np.ndarray]:
    """Time [s] and speed [m/s] at `s` of the fastest motion from (s0, v0) to rest at
    `length` within `lim` (a trapezoid or a triangle; infinite jerk, as the profiles)."""
    a, d, vm = lim.a_mps2, lim.d_mps2, lim.v_mps
    dist = np.maximum(length - s0, 0.0)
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


@lru_cache(maxsize=4)
def _stop_tables(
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


@lru_cache(maxsize=256)
def _leg_bins(
    leg: LegPlan, fab_map: FabMap, grid: ZoneGrid, config: SimConfig, theta0: float
) -> _Leg:
    nav = config.nav
    length = leg.distance_m
    n = max(1, math.ceil(length / BIN_M - 1e-9))
    edges = np.minimum(np.arange(n + 1) * BIN_M, length)
    s_bin = (edges[:-1] + edges[1:]) / 2
    ds_bin = np.diff(edges)
    t_bin = np.array([leg.profile.time_at(float(s)) for s in s_bin])
    ux, uy = math.cos(leg.heading_rad), math.sin(leg.heading_rad)
    zones = tuple(grid.zone_at(leg.start.x + ux * s, leg.start.y + uy * s) for s in s_bin)
    half_along, half_across = half_extents(config.robot, leg.heading_rad, theta0)
    bypass = _bypass_here(leg, fab_map, nav, s_bin, half_along, half_across)
    return _Leg(length, leg.planned_end_s, t_bin, s_bin, ds_bin, zones, bypass)


def _bypass_here(
    leg: LegPlan,
    fab_map: FabMap,
    nav: NavParams,
    s_bin: np.ndarray,
    half_along: float,
    half_across: float,
) -> np.ndarray:
    """For an obstacle stepping in at each of `s_bin`: 1 if the navigator would bypass it
    there, 0 if it would wait, -1 if its lasers would not see it on this leg.

    `lookout.choose_bypass` on every bin at once, with no laser hit but the obstacle's:
    the room beside it from the map, left first, within the largest bypass offset."""
    length = leg.distance_m
    d_stop = AHEAD_M - nav.protection_m
    s_robot = np.minimum(s_bin + d_stop, length)
    s_near = s_bin + AHEAD_M + half_along
    s_far = np.minimum(
        s_near + lookout.ASSUMED_DEPTH_M + nav.clearance_m + 2 * half_along,
        length + half_along,
    )
    seen = s_near <= length + half_along + nav.protection_m
    out = np.where(seen, 0, -1).astype(np.int8)
    free = np.zeros(len(s_bin), dtype=bool)
    e_target = OBSTACLE_M / 2 + nav.clearance_m + half_across
    if e_target <= nav.max_bypass_offset_m:
        outer = e_target + half_across + nav.clearance_m
        origin = (leg.start.x, leg.start.y)
        for side in (1, -1):
            room = lateral_clearances(
                fab_map, origin, leg.heading_rad, s_robot - half_along, s_far, 0.0, side
            )
            free |= room >= outer
    out[seen & free & (s_far > s_robot)] = 1
    return out


@dataclass(slots=True)
class _Walk:
    """Every draw of one mission, walked leg by leg: leg j restarted from (s_r, v_r) at
    time t_r (mission time); `held`: when the robot came to the obstacle it last waited
    for (NaN when the last one was bypassed, or none was met on this leg yet)."""

    plan: MissionPlan
    config: SimConfig
    t_r: np.ndarray
    s_r: np.ndarray
    v_r: np.ndarray
    held: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.held = np.full(len(self.t_r), np.nan)

    def meet(
        self,
        j: int,
        leg: _Leg,
        r: np.ndarray,
        s_at: np.ndarray,
        t_plan: np.ndarray,
        blocking: np.ndarray,
        bypass: np.ndarray,
    ) -> None:
        """Draws `r` (distinct) each meet one obstacle stepping in at `s_at` along leg j
        (planned there at `t_plan`), staying `blocking` s; bypassed where `bypass`.

        One that steps in while the robot still deals with the one before, short of where
        it went on from, joins that one: a bypass passes both, a wait lasts until both left."""
        nav = self.config.nav
        inside = s_at < self.s_r[r]
        if inside.any():
            ri, held = r[inside], self.held[r[inside]]
            waited = ~np.isnan(held)
            self.t_r[ri[waited]] = np.maximum(
                self.t_r[ri[waited]], held[waited] + blocking[inside][waited] + nav.clear_s
            )
            keep = ~inside
            r, s_at, t_plan = r[keep], s_at[keep], t_plan[keep]
            blocking, bypass = blocking[keep], bypass[keep]
        lim = self.plan.max_limits
        stop_dur, stop_pos, stop_vel = _stop_tables(self.config.rec, nav, AHEAD_M)
        d_stop = AHEAD_M - nav.protection_m
        s_b = s_at
        t_fast, v_fast = _fast(self.s_r[r], self.v_r[r], leg.length, s_b, lim)
        on_plan = t_plan >= self.t_r[r] + t_fast
        arrive = np.where(on_plan, t_plan, self.t_r[r] + t_fast)
        v_plan = np.interp(t_plan, *_plan_speed(self.plan.legs[j]))
        v = np.where(on_plan, v_plan, v_fast)
        vi = np.clip(np.rint(v / (_STOP_V[1] - _STOP_V[0])), 0, len(_STOP_V) - 1).astype(int)
        t_stop = stop_dur[vi]
        stopped = blocking >= t_stop
        bypass = bypass & stopped  # one that leaves before the robot is at rest is not passed
        ti = np.clip(np.rint(blocking / (_STOP_T[1] - _STOP_T[0])), 0, len(_STOP_T) - 1)
        ti = ti.astype(int)
        wait_t = np.where(stopped, arrive + blocking + nav.clear_s, arrive + blocking)
        wait_s = np.where(stopped, s_b + d_stop, s_b + stop_pos[vi, ti])
        wait_v = np.where(stopped, 0.0, stop_vel[vi, ti])
        self.t_r[r] = np.where(bypass, arrive + t_stop + BYPASS_S, wait_t)
        self.s_r[r] = np.minimum(np.where(bypass, s_b + d_stop + BYPASS_M, wait_s), leg.length)
        self.v_r[r] = np.where(bypass, 0.0, wait_v)
        self.held[r] = np.where(bypass, np.nan, arrive)

    def end_leg(self, leg: _Leg) -> None:
        """The leg ends on plan, or as soon as the max limits allow from the last restart."""
        n = len(self.t_r)
        t_end, _ = _fast(
            self.s_r, self.v_r, leg.length, np.full(n, leg.length), self.plan.max_limits
        )
        self.t_r = np.maximum(leg.planned_end, self.t_r + t_end)
        self.s_r = np.zeros(n)
        self.v_r = np.zeros(n)
        self.held = np.full(n, np.nan)


def _start(
    plan: MissionPlan,
    config: SimConfig,
    n: int,
    start_delay_s: float | np.ndarray,
    progress: Progress | None,
) -> tuple[int, _Walk]:
    if progress is None:
        delay = np.broadcast_to(np.asarray(start_delay_s, dtype=float), (n,))
        t_r = plan.legs[0].planned_start_s + delay
        return 0, _Walk(plan, config, t_r.astype(float), np.zeros(n), np.zeros(n))
    if not 0 <= progress.leg < len(plan.legs):
        raise ValueError(f"progress.leg {progress.leg} is not a leg of this plan")
    return progress.leg, _Walk(
        plan,
        config,
        np.full(n, progress.tau_s),
        np.full(n, progress.s_m),
        np.full(n, max(progress.v_mps, 0.0)),
    )


def _result(walk: _Walk, deadline_s: float) -> Forecast:
    lateness = np.maximum(walk.t_r - deadline_s, 0.0)
    p50, p90 = np.quantile(lateness, (0.5, 0.9))
    return Forecast(
        p_late=float(np.mean(lateness > ON_TIME_TOLERANCE_S)),
        lateness_p50_s=float(p50),
        lateness_p90_s=float(p90),
        samples=len(lateness),
        end_s=walk.t_r,
        lateness_s=lateness,
    )


def forecast(
    plan: MissionPlan,
    fab_map: FabMap,
    model: ObstacleModel,
    *,
    deadline_s: float | None = None,
    start_delay_s: float | np.ndarray = 0.0,
    progress: Progress | None = None,
    samples: int = DEFAULT_SAMPLES,
    seed: int = 0,
    config: SimConfig | None = None,
    theta0: float = 0.0,
) -> Forecast:
    """P(late) and the lateness quantiles of `plan` (mission time, its planned start at 0)
    against `deadline_s` (default: the plan's), over `samples` draws of the obstacles.

    `start_delay_s`: how late it starts, one value or one per draw (a queue ahead of it).
    `progress`: a mission under way; only what remains of it is forecast (and the
    start delay is ignored)."""
    if samples < 1:
        raise ValueError(f"samples must be at least 1; got {samples}")
    config = config or SimConfig()
    rng = np.random.default_rng(seed)
    legs = [_leg_bins(leg, fab_map, model.grid, config, theta0) for leg in plan.legs]
    first, walk = _start(plan, config, samples, start_delay_s, progress)
    route_zones = sorted({z for leg in legs[first:] for z in leg.zone_bin})
    zone_models = {z: model.of(z) for z in route_zones}
    rates = {z: zone_models[z].draw_rates(rng, samples) for z in route_zones}
    carried: np.ndarray = np.zeros(samples, dtype=bool)
    for j in range(first, len(legs)):
        leg = legs[j]
        lam = np.empty((samples, len(leg.s_bin)))
        for k, z in enumerate(leg.zone_bin):
            lam[:, k] = rates[z] * leg.ds_bin[k]
        hit = rng.random(lam.shape) < -np.expm1(-lam)  # P(at least one) in each bin
        if j == first:
            hit &= leg.s_bin[None, :] > walk.s_r[:, None]
        hit[:, 0] |= carried
        # One that steps in when the waypoint is closer than AHEAD_M stands on the next
        # leg's path (placed ahead along the route): met as that leg starts.
        carried = np.asarray((hit & (leg.bypass_bin[None, :] < 0)).any(axis=1), dtype=bool)
        hit &= leg.bypass_bin[None, :] >= 0
        rows, bins = np.nonzero(hit)  # row-major: each draw's obstacles in order along the leg
        blocking = np.empty(len(rows))
        zone_of = np.array(leg.zone_bin)[bins] if len(bins) else np.empty(0, dtype=str)
        for z in sorted(set(zone_of.tolist())):
            mask = zone_of == z
            blocking[mask] = zone_models[z].draw_blocking(rng, int(mask.sum()))
        rank = np.zeros(len(rows), dtype=int)
        if len(rows):
            starts = np.r_[0, np.flatnonzero(np.diff(rows)) + 1]
            rank = np.arange(len(rows)) - np.repeat(starts, np.diff(np.r_[starts, len(rows)]))
        for k in range(int(rank.max(initial=-1)) + 1):
            sel = rank == k
            b = bins[sel]
            walk.meet(
                j, leg, rows[sel], leg.s_bin[b], leg.t_bin[b], blocking[sel],
                leg.bypass_bin[b] == 1,
            )  # fmt: skip
        walk.end_leg(leg)
    return _result(walk, plan.deadline_s if deadline_s is None else deadline_s)


@dataclass(frozen=True, slots=True)
class Met:
    """One obstacle given rather than drawn: on leg `leg` (0-based), stepping in when the
    robot is `s_m` along it, staying `blocking_s`."""

    leg: int
    s_m: float
    blocking_s: float


def lateness_with(
    plan: MissionPlan,
    fab_map: FabMap,
    met: list[Met],
    *,
    deadline_s: float | None = None,
    config: SimConfig | None = None,
    theta0: float = 0.0,
) -> float:
    """[s] The surrogate's lateness of `plan` with exactly the obstacles `met` (the check of
    the surrogate against the full simulation, one case at a time)."""
    config = config or SimConfig()
    grid = ZoneGrid.of_map(fab_map)  # the zones do not matter when the obstacles are given
    legs = [_leg_bins(leg, fab_map, grid, config, theta0) for leg in plan.legs]
    _, walk = _start(plan, config, 1, 0.0, None)
    carried: list[Met] = []
    for j, leg in enumerate(legs):
        lp = plan.legs[j]
        half_along, half_across = half_extents(config.robot, lp.heading_rad, theta0)
        mine = [Met(j, 0.0, m.blocking_s) for m in carried]
        carried = []
        for m in [*mine, *sorted((m for m in met if m.leg == j), key=lambda m: m.s_m)]:
            at = np.array([m.s_m])
            here = _bypass_here(lp, fab_map, config.nav, at, half_along, half_across)
            if here[0] < 0:
                carried.append(m)
                continue
            walk.meet(
                j, leg, np.array([0]), at, np.array([lp.profile.time_at(m.s_m)]),
                np.array([m.blocking_s]), here == 1,
            )  # fmt: skip
        walk.end_leg(leg)
    deadline = plan.deadline_s if deadline_s is None else deadline_s
    return float(max(walk.t_r[0] - deadline, 0.0))


@lru_cache(maxsize=256)
def _plan_speed(leg: LegPlan) -> tuple[np.ndarray, np.ndarray]:
    """The planned speed of a leg at its profile's breakpoints: (t, v) for np.interp."""
    tb, _, vb = leg.profile.boundaries
    return np.asarray(tb, dtype=float), np.asarray(vb, dtype=float)
