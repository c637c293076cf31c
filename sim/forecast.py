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
  A bypass costs `BYPASS_S` once at rest and ends `BYPASS_M` further on, at rest; what
  steps in while it is under way lengthens it, holds it aside, or is met after it
  (`sim.forecast_walk`).
- From there the robot recovers at the max limits: it reaches each place no earlier than
  its plan and no earlier than the fastest motion from where it restarted, and ends each
  leg at its planned end or, when it cannot make that, as soon as the max limits allow;
  the next leg then starts late (the delay carries on, as in `MissionRun.replan`).
The full simulation is the judge: `ontime bench --only forecast` measures how well these
forecasts are calibrated against it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from sim import lookout
from sim.fabmap import FabMap
from sim.forecast_walk import AHEAD_M as AHEAD_M
from sim.forecast_walk import BYPASS_M as BYPASS_M
from sim.forecast_walk import BYPASS_S as BYPASS_S
from sim.forecast_walk import OBSTACLE_M as OBSTACLE_M
from sim.forecast_walk import Leg, Walk
from sim.lasers import lateral_clearances
from sim.obstacle_model import ObstacleModel
from sim.params import NavParams, SimConfig
from sim.placement import half_extents
from sim.planning import LegPlan, MissionPlan
from sim.types import Action
from sim.zones import ZoneGrid

ON_TIME_TOLERANCE_S = 0.1
"""[s] a mission that ends this late or less is on time (late is more than this)."""
BIN_M = 1.0
"""[m] the route is cut into bins this long: at most one obstacle steps in per bin."""
DEFAULT_SAMPLES = 1000


@dataclass(frozen=True, slots=True)
class Blocked:
    """The obstacle the robot of a running mission deals with now: braking for it,
    waiting for it to leave, or bypassing it."""

    since_s: float  # [s] mission time it was detected
    s_m: float  # [m] along the leg under way: where the robot was then
    v_mps: float  # [m/s] the robot's speed along it then
    x: float  # [m] where the robot was then: the zone whose blocking time it has
    y: float  # [m]
    action: Action | None = None
    """What the robot decided at rest before it (`wait`, `bypass_left`, `bypass_right`);
    None: it still brakes, and decides as the navigator would at that place."""


@dataclass(frozen=True, slots=True)
class Progress:
    """Where a running mission is now: what remains of it is forecast."""

    leg: int  # 0-based index of the leg under way
    s_m: float  # [m] along it
    v_mps: float  # [m/s] speed along it
    tau_s: float  # [s] mission time now
    blocked: Blocked | None = None
    """The obstacle it deals with: met from its detection, its blocking time drawn given
    how long it has stood already (`ZoneModel.draw_blocking_after`)."""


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


@lru_cache(maxsize=256)
def _leg_bins(
    leg: LegPlan, fab_map: FabMap, grid: ZoneGrid, config: SimConfig, theta0: float
) -> Leg:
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
    return Leg(length, leg.planned_end_s, t_bin, s_bin, ds_bin, zones, bypass, half_along)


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


def _start(
    plan: MissionPlan,
    config: SimConfig,
    n: int,
    start_delay_s: float | np.ndarray,
    progress: Progress | None,
) -> tuple[int, Walk]:
    if progress is None:
        delay = np.broadcast_to(np.asarray(start_delay_s, dtype=float), (n,))
        t_r = plan.legs[0].planned_start_s + delay
        return 0, Walk(plan, config, t_r.astype(float), np.zeros(n), np.zeros(n))
    if not 0 <= progress.leg < len(plan.legs):
        raise ValueError(f"progress.leg {progress.leg} is not a leg of this plan")
    return progress.leg, Walk(
        plan,
        config,
        np.full(n, progress.tau_s),
        np.full(n, progress.s_m),
        np.full(n, max(progress.v_mps, 0.0)),
    )


def _result(walk: Walk, deadline_s: float) -> Forecast:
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


def within_p90(lateness_s: np.ndarray, p90_s: np.ndarray) -> np.ndarray:
    """Whether each mission's lateness [s] is within its forecast's lateness p90 [s]: at
    or below it, or on time (`ON_TIME_TOLERANCE_S` late or less: its hundredths of a
    second are not lateness, as P(late) counts the draws). The p90's coverage is the share
    of missions within it, in the benches and in GET /history/forecast alike."""
    lateness = np.asarray(lateness_s, dtype=float)
    return np.asarray((lateness <= ON_TIME_TOLERANCE_S) | (lateness <= np.asarray(p90_s)))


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
    s_from = walk.s_r.copy()  # [m] the obstacles still to step in, from here on
    if progress is not None and progress.blocked is not None:
        _meet_blocked(walk, first, legs[first], model, progress, progress.blocked, rng)
    carried: np.ndarray = np.zeros(samples, dtype=bool)
    for j in range(first, len(legs)):
        leg = legs[j]
        lam = np.empty((samples, len(leg.s_bin)))
        for k, z in enumerate(leg.zone_bin):
            lam[:, k] = rates[z] * leg.ds_bin[k]
        hit = rng.random(lam.shape) < -np.expm1(-lam)  # P(at least one) in each bin
        if j == first:
            hit &= leg.s_bin[None, :] > s_from[:, None]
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


def _meet_blocked(
    walk: Walk,
    j: int,
    leg: Leg,
    model: ObstacleModel,
    progress: Progress,
    blocked: Blocked,
    rng: np.random.Generator,
) -> None:
    """Every draw meets the obstacle the robot stands before, walked from its detection:
    its blocking time is the law of its zone given that it has stood until now."""
    n = len(walk.t_r)
    zone = model.of(model.grid.zone_at(blocked.x, blocked.y))
    elapsed = max(progress.tau_s - blocked.since_s, 0.0)
    blocking = zone.draw_blocking_after(rng, n, elapsed)
    k = min(max(int(blocked.s_m // BIN_M), 0), len(leg.s_bin) - 1)
    if blocked.action is None:
        bypass = np.full(n, leg.bypass_bin[k] == 1)
    else:
        bypass = np.full(n, blocked.action in ("bypass_left", "bypass_right"))
    walk.t_r[:] = blocked.since_s
    walk.s_r[:] = min(max(blocked.s_m, 0.0), leg.length)
    walk.v_r[:] = max(blocked.v_mps, 0.0)
    at = np.full(n, walk.s_r[0])
    walk.meet(j, leg, np.arange(n), at, np.full(n, -np.inf), blocking, bypass)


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
