"""The forecast with an obstacle model learned from history: random missions run through the
full simulation teach the service's `ZoneHistory` (their obstacle events, as the service
stores them), then new missions are forecast with what it learned and judged against
their own full simulation, beside the forecast that knows the true distribution; on the
forecast bench's zoned distribution and on one continuous across zones."""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from cli.benchmarks.forecast import (
    BLOCKING_MEDIAN_S,
    BLOCKING_SIGMA,
    SAMPLES,
    Case,
    calibrate,
    cases,
    zone_rates,
)
from service.fleet.zonehistory import OBSTACLE_EVENTS, ZoneHistory
from service.store.records import CompletedRoute, EventRecord
from sim.events import wire
from sim.fabmap import load_map
from sim.forecast import forecast, within_p90
from sim.obstacle_model import ObstacleModel
from sim.planning import plan_mission
from sim.types import MissionSpec
from sim.zones import ZoneGrid

LEARN_MISSIONS = 1000
JUDGED_MISSIONS = 300
LEARN_SEED = 101  # the history's missions (the judged ones are the forecast bench's)
MIN_EXPOSURE_M = 150.0  # [m] zones compared with their true rate
CONTINUOUS_SHAPE = 0.5  # the Gamma of the continuous distribution's zone rates
CONTINUOUS_SEED = 17


def history_of(case: Case) -> CompletedRoute:
    """One learning mission through the full simulation: its route and obstacle events."""
    from sim.runner import simulate

    result = simulate(case.spec, load_map("paper"), seed=case.index)
    route = ((case.spec.start.x, case.spec.start.y), *((w.x, w.y) for w in case.spec.waypoints))
    events = []
    for ev in result.events:
        kind, data = wire(ev)
        if kind in OBSTACLE_EVENTS:
            events.append(EventRecord(str(case.index), "r1", ev.t_s, "", kind, data))
    return CompletedRoute(route, tuple(events))


def _rates_against_truth(model: ObstacleModel, rates: dict[str, float]) -> dict[str, Any]:
    """The learned rate over the true one, in the zones with `MIN_EXPOSURE_M` of exposure
    (the model's own metres)."""
    zones = [z for z in model.with_history() if z.metres >= MIN_EXPOSURE_M]
    learned = np.array([z.rate_per_m for z in zones])
    true = np.array([rates[z.zone.id] for z in zones])
    exposure = sum(z.metres for z in zones)

    def ranks(v: np.ndarray) -> np.ndarray:
        """Ranks from 0, ties sharing the mean of theirs."""
        order = np.argsort(v, kind="stable")
        r = np.empty(len(v))
        r[order] = np.arange(len(v), dtype=float)
        for value in np.unique(v):
            same = v == value
            r[same] = r[same].mean()
        return r

    if not zones:
        return {"zones": 0}
    busy = true > 0.1
    return {
        "zones": len(zones),
        "busy_zones": int(busy.sum()),
        "exposure_m": round(exposure, 1),
        "obstacles_counted": int(sum(z.obstacles for z in zones)),
        "mean_learned_over_mean_true": round(float(learned.mean() / true.mean()), 3),
        "busy_zones_median_ratio": (
            round(float(np.median(learned[busy] / true[busy])), 3) if busy.any() else None
        ),
        "quiet_zones_median_ratio": (
            round(float(np.median(learned[~busy] / true[~busy])), 3) if (~busy).any() else None
        ),
        "spearman": round(float(np.corrcoef(ranks(learned), ranks(true))[0, 1]), 3),
    }


def continuous_rates(grid: ZoneGrid, seed: int = CONTINUOUS_SEED) -> dict[str, float]:
    """[1/m] each zone's rate drawn from a Gamma (shape `CONTINUOUS_SHAPE`, the zoned
    distribution's mean): a fab whose zones differ by degrees rather than busy or quiet."""
    rng = np.random.default_rng(seed)
    mean = float(np.mean(list(zone_rates(grid).values())))
    zones = [z.id for z in grid.zones()]
    drawn = rng.gamma(CONTINUOUS_SHAPE, mean / CONTINUOUS_SHAPE, len(zones))
    return {z: float(r) for z, r in zip(zones, drawn, strict=True)}


def _learned_on(rates: dict[str, float], learn: int, judged: int) -> dict[str, Any]:
    """`learn` missions teach the model, `judged` others are forecast with it and with the
    true distribution (the ceiling), each against its full simulation."""
    fab_map = load_map("paper")
    grid = ZoneGrid.of_map(fab_map)
    workers = max(1, min(os.cpu_count() or 1, 8))
    with ProcessPoolExecutor(workers) as pool:
        routes = list(pool.map(history_of, cases(learn, seed=LEARN_SEED, rates=rates), chunksize=8))
    history = ZoneHistory(fab_map)
    history.learn(routes)
    todo = cases(judged, rates=rates)
    known = ObstacleModel.known(grid, rates, BLOCKING_MEDIAN_S, BLOCKING_SIGMA)
    scores = calibrate(todo, history.model)  # forecast with what was learned, then run
    ceiling = np.empty(len(todo))
    for k, c in enumerate(todo):  # the same missions, forecast knowing the distribution
        plan = plan_mission(MissionSpec(c.spec.start, c.spec.waypoints, c.spec.policy))
        ceiling[k] = forecast(plan, fab_map, known, samples=SAMPLES, seed=c.index).p_late
    late = scores.late
    out: dict[str, Any] = {"learned_from": learn, "missions": len(todo)}
    out["learned"] = {
        **scores.brier(),
        "mean_p_late": round(float(scores.p_late.mean()), 4),
        "p90_coverage": round(float(np.mean(within_p90(scores.lateness_s, scores.p90_s))), 4),
    }
    clim = float(np.mean((late.mean() - late) ** 2))
    brier = float(np.mean((ceiling - late) ** 2))
    out["ceiling"] = {
        "brier": round(brier, 4),
        "brier_skill": round(1 - brier / clim, 4) if clim > 0 else None,
        "mean_p_late": round(float(ceiling.mean()), 4),
    }
    out["rates"] = _rates_against_truth(history.model, rates)
    return out


def on_both(run: Callable[[dict[str, float]], dict[str, Any]], continuous: bool) -> dict[str, Any]:
    """`run` of the zoned distribution's rates [1/m] and, with `continuous`, of those drawn
    from a Gamma (`continuous_rates`), keyed "zoned" and "continuous"."""
    grid = ZoneGrid.of_map(load_map("paper"))
    out = {"zoned": run(zone_rates(grid))}
    if continuous:
        out["continuous"] = {"shape": CONTINUOUS_SHAPE, **run(continuous_rates(grid))}
    return out


def bench_forecast_learned(
    learn: int = LEARN_MISSIONS, judged: int = JUDGED_MISSIONS, continuous: bool = True
) -> dict[str, Any]:
    """The learned forecast on the forecast bench's zoned distribution and, with
    `continuous`, on one whose zone rates are drawn from a Gamma."""
    return on_both(lambda rates: _learned_on(rates, learn, judged), continuous)
