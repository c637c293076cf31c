"""How well the forecast is calibrated: random missions on the paper map, obstacles from a
known distribution, each forecast against its own run through the full simulation."""

from __future__ import annotations

import itertools
import math
import os
import random
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sim.fabmap import FabMap, load_map
from sim.fleetrun import random_free_point
from sim.forecast import (
    AHEAD_M,
    OBSTACLE_M,
    ON_TIME_TOLERANCE_S,
    Met,
    forecast,
    lateness_with,
    within_p90,
)
from sim.obstacle_model import ObstacleModel
from sim.planning import MissionPlan, check_on_map, plan_mission
from sim.profiles import REC, t_min
from sim.types import Disturbance, MissionSpec, Pose, Waypoint
from sim.zones import ZoneGrid

MISSIONS = 500
SAMPLES = 1000
SEED = 13
BUSY_SHARE = 0.15
BUSY_RATE_PER_M = 1 / 3
QUIET_RATE_PER_M = 1 / 1000
"""[1/m] the known distribution: a zone is busy (people and carts cross it all the time:
an obstacle every 3 m travelled) with probability 0.15, else quiet (one every km)..."""
BLOCKING_MEDIAN_S = 12.0
BLOCKING_SIGMA = 0.9
"""...and stay a log-normal time: median 12 s, log standard deviation 0.9 (p90 38 s)."""
SLACK = (1.0, 1.6)
"""Each leg is planned at this many times its t_min at the recommended limits (uniform)."""
UNIFORM_MISSIONS = 200  # the contrast: a fab as busy on average, but everywhere alike
BINS = 10  # reliability bins of width 0.1
MIN_BIN_N = 30  # bins with fewer missions are shown but not judged


@dataclass(frozen=True, slots=True)
class Case:
    index: int
    spec: MissionSpec  # with the drawn obstacles as scripted disturbances


def random_mission(fab_map: FabMap, rng: random.Random, start: Pose | None = None) -> MissionSpec:
    """A feasible mission of 1-3 straight legs (5-60 m each, 120 m at most) between free
    points of `fab_map`, each leg planned at `SLACK` times its t_min; from `start` when
    given (where a robot stands), else from a free point."""

    def free_point() -> tuple[float, float]:
        return random_free_point(fab_map, rng)

    while True:
        chain = [free_point() if start is None else (start.x, start.y)]
        for _ in range(rng.randint(1, 3)):
            chain.append(free_point())
        lengths = [math.dist(a, b) for a, b in itertools.pairwise(chain)]
        if min(lengths) < 5.0 or max(lengths) > 60.0 or sum(lengths) > 120.0:
            continue
        wps = tuple(
            Waypoint(x, y, 0.0, _planned_s(t_min(d, REC), rng.uniform(*SLACK)))
            for (x, y), d in zip(chain[1:], lengths, strict=True)
        )
        spec = MissionSpec(Pose(*chain[0], 0.0) if start is None else start, wps)
        if not check_on_map(spec, fab_map):
            return spec


def _planned_s(t_min_s: float, slack: float) -> float:
    """[s] a leg's planned duration: `slack` times its t_min [s], in hundredths, never
    rounded below t_min (a slack of 1.0004 on an 11.02 s leg would be refused)."""
    return max(round(t_min_s * slack, 2), math.ceil(t_min_s * 100.0) / 100.0)


def zone_rates(grid: ZoneGrid, seed: int = SEED) -> dict[str, float]:
    """[1/m] each zone's rate in the known distribution (seeded: the same fab each time)."""
    rng = random.Random(seed)
    return {
        z.id: BUSY_RATE_PER_M if rng.random() < BUSY_SHARE else QUIET_RATE_PER_M
        for z in grid.zones()
    }


def with_obstacles(
    spec: MissionSpec, grid: ZoneGrid, rates: dict[str, float], rng: np.random.Generator
) -> MissionSpec:
    """`spec` with obstacles from the known distribution: along the route a Poisson process
    at each zone's rate; each steps in `AHEAD_M` ahead of the robot when the robot comes to
    its place (`at_m`), and stays a log-normal blocking time."""
    plan = plan_mission(spec)
    found: list[Disturbance] = []
    done = 0.0
    for lp in plan.legs:
        s0 = 0.0
        for zone, metres in grid.segment_lengths(lp.start.x, lp.start.y, lp.end.x, lp.end.y):
            count = rng.poisson(rates[zone] * metres)
            for s in np.sort(rng.uniform(s0, s0 + metres, count)):
                blocking = BLOCKING_MEDIAN_S * math.exp(BLOCKING_SIGMA * rng.normal())
                found.append(
                    Disturbance(
                        at_s=0.0,
                        width_m=OBSTACLE_M,
                        depth_m=OBSTACLE_M,
                        lifetime_s=round(max(blocking, 0.01), 2),
                        ahead_m=AHEAD_M,
                        at_m=round(done + float(s), 3),
                    )
                )
            s0 += metres
        done += lp.distance_m
    return MissionSpec(spec.start, spec.waypoints, spec.policy, tuple(found))


def cases(n: int, seed: int = SEED, rates: dict[str, float] | None = None) -> list[Case]:
    """`n` random missions with their obstacles (the zoned fab's unless `rates` given)."""
    fab_map = load_map("paper")
    grid = ZoneGrid.of_map(fab_map)
    rates = zone_rates(grid, seed) if rates is None else rates
    rng = random.Random(seed)
    draws = np.random.default_rng(seed)
    return [
        Case(i, with_obstacles(random_mission(fab_map, rng), grid, rates, draws)) for i in range(n)
    ]


def _run(case: Case) -> float:
    from sim.runner import simulate

    return simulate(case.spec, load_map("paper"), seed=case.index).final_lateness_s


def reliability(p: np.ndarray, late: np.ndarray, bins: int = BINS) -> list[list[float | int]]:
    """[[p_low, p_high, predicted_mean, observed_freq, n], ...] of the bins with a mission; a
    forecast on a bin's edge (0.3) is in the bin it opens, whatever its binary rounding, as
    the service's GET /history/forecast bins it."""
    out: list[list[float | int]] = []
    edges = np.linspace(0.0, 1.0, bins + 1)
    idx = np.clip(np.floor(np.asarray(p) * bins + 1e-9).astype(int), 0, bins - 1)
    for b in range(bins):
        sel = idx == b
        if sel.any():
            out.append(
                [
                    round(float(edges[b]), 2),
                    round(float(edges[b + 1]), 2),
                    round(float(p[sel].mean()), 4),
                    round(float(late[sel].mean()), 4),
                    int(sel.sum()),
                ]
            )
    return out


@dataclass(frozen=True, slots=True)
class Scores:
    p_late: np.ndarray  # forecast, per mission
    p90_s: np.ndarray  # forecast lateness p90 [s]
    lateness_s: np.ndarray  # full simulation [s]
    given_s: np.ndarray  # the surrogate's lateness with the mission's very obstacles [s]
    ms: list[float]  # time of each forecast [ms]

    @property
    def late(self) -> np.ndarray:
        return (self.lateness_s > ON_TIME_TOLERANCE_S).astype(float)

    def brier(self) -> dict[str, Any]:
        return brier_of(self.p_late, self.late)


def brier_of(p_late: np.ndarray, late: np.ndarray) -> dict[str, Any]:
    """The Brier score of the forecasts `p_late` of missions late (1) or not (0), its
    climatology (the missions' own share late forecast for each) and the skill over it."""
    brier = float(np.mean((p_late - late) ** 2))
    base = float(late.mean())
    clim = float(np.mean((base - late) ** 2))
    return {
        "missions": len(late),
        "late_share": round(base, 4),
        "brier": round(brier, 4),
        "brier_climatology": round(clim, 4),
        "brier_skill": round(1 - brier / clim, 4) if clim > 0 else None,
    }


def calibrate(todo: list[Case], model: ObstacleModel) -> Scores:
    """Forecast each case (1000 draws, timed one at a time, cold: every route is new),
    then run each through the full simulation (plant, estimator, controller, lasers,
    navigator) on every core."""
    fab_map = load_map("paper")
    p = np.empty(len(todo))
    p90 = np.empty(len(todo))
    given = np.empty(len(todo))
    ms: list[float] = []
    for k, c in enumerate(todo):
        plan = plan_mission(MissionSpec(c.spec.start, c.spec.waypoints, c.spec.policy))
        t0 = time.perf_counter()
        f = forecast(plan, fab_map, model, samples=SAMPLES, seed=c.index)
        ms.append((time.perf_counter() - t0) * 1e3)
        p[k], p90[k] = f.p_late, f.lateness_p90_s
        given[k] = lateness_with(plan, fab_map, _met(plan, c.spec))
    workers = max(1, min(os.cpu_count() or 1, 8))
    with ProcessPoolExecutor(workers) as pool:
        lateness = np.array(list(pool.map(_run, todo, chunksize=4)))
    return Scores(p, p90, lateness, given, ms)


def _met(plan: MissionPlan, spec: MissionSpec) -> list[Met]:
    """The obstacles of places of `spec`, as `lateness_with` takes them."""
    out = []
    for d in spec.disturbances:
        assert d.at_m is not None and d.lifetime_s is not None
        done = 0.0
        for j, lp in enumerate(plan.legs):
            if d.at_m < done + lp.distance_m or j == len(plan.legs) - 1:
                out.append(Met(j, d.at_m - done, d.lifetime_s))
                break
            done += lp.distance_m
    return out


def bench_forecast(
    missions: int = MISSIONS, out: Path | None = None, uniform_missions: int = UNIFORM_MISSIONS
) -> dict[str, Any]:
    """The forecast of `missions` random missions with the model of the known (zoned)
    distribution against the full simulation; and, for contrast, `uniform_missions` in a
    fab with the same mean rate everywhere."""
    fab_map = load_map("paper")
    grid = ZoneGrid.of_map(fab_map)
    rates = zone_rates(grid)
    model = ObstacleModel.known(grid, rates, BLOCKING_MEDIAN_S, BLOCKING_SIGMA)
    scores = calibrate(cases(missions), model)
    bins = reliability(scores.p_late, scores.late)
    judged = [b for b in bins if int(b[4]) >= MIN_BIN_N]
    result: dict[str, Any] = {
        **scores.brier(),
        "samples": SAMPLES,
        "reliability": bins,
        "worst_judged_bin_gap": round(max((abs(b[2] - b[3]) for b in judged), default=0.0), 4),
        "p90_coverage": round(float(np.mean(within_p90(scores.lateness_s, scores.p90_s))), 4),
        "surrogate_agrees_on_late": round(
            float(np.mean((scores.given_s > ON_TIME_TOLERANCE_S) == (scores.late > 0))), 4
        ),
        "surrogate_mean_abs_error_s": round(
            float(np.mean(np.abs(scores.given_s - scores.lateness_s))), 2
        ),
        "surrogate_worst_error_s": round(
            float(np.max(np.abs(scores.given_s - scores.lateness_s), initial=0.0)), 2
        ),
        "ms_per_mission_1000_samples": round(float(np.mean(scores.ms)), 2),
        "ms_per_mission_p95": round(float(np.percentile(scores.ms, 95)), 2),
        "distribution": {
            "busy_zone_share": BUSY_SHARE,
            "busy_rate_per_m": round(BUSY_RATE_PER_M, 4),
            "quiet_rate_per_m": QUIET_RATE_PER_M,
            "blocking_median_s": BLOCKING_MEDIAN_S,
            "blocking_sigma": BLOCKING_SIGMA,
            "slack": list(SLACK),
        },
    }
    if uniform_missions > 0:
        mean_rate = sum(rates.values()) / len(rates)
        flat = {z: mean_rate for z in rates}
        uniform = ObstacleModel.known(grid, flat, BLOCKING_MEDIAN_S, BLOCKING_SIGMA)
        result["uniform_fab"] = {
            "rate_per_m": round(mean_rate, 5),
            **calibrate(cases(uniform_missions, rates=flat), uniform).brier(),
        }
    if out is not None:
        from cli.figures import reliability_figure

        figure = reliability_figure(bins, scores.p_late.tolist(), result, out, MIN_BIN_N)
        result["figure"] = str(figure)
    return result
