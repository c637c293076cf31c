"""The learned forecast judged through the live service: a fresh `ontime serve` learns the
fab's obstacles from the missions its robots complete (their obstacles drawn from a known
distribution and sent as `disturbances` placed by `at_m`), then forecasts new missions in
its 201 answers; those are judged against the outcomes the service recorded, beside the
forecast that knows the true distribution (the ceiling), and GET /history/forecast's own
figures are checked against the bench's. On the forecast bench's zoned distribution and on
the continuous one of `forecast_learned`."""

from __future__ import annotations

import asyncio
import math
import os
import random
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from cli.benchmarks.forecast import (
    BLOCKING_MEDIAN_S,
    BLOCKING_SIGMA,
    MIN_BIN_N,
    SAMPLES,
    Case,
    _run,
    brier_of,
    random_mission,
    reliability,
    with_obstacles,
)
from cli.benchmarks.forecast_learned import on_both
from cli.benchmarks.service import _serve, periods_on_time
from service.clock import iso_from_unix
from service.schemas.missionfile import mission_to_dict
from sim.fabmap import FabMap, load_map
from sim.fleetrun import random_free_point
from sim.forecast import ON_TIME_TOLERANCE_S, forecast, within_p90
from sim.obstacle_model import ObstacleModel
from sim.planning import plan_mission
from sim.types import MissionSpec, Pose
from sim.zones import ZoneGrid

ROBOTS = 6
SPEED = 10.0  # world time against the wall clock (BENCHMARKS.md: how well it keeps up)
LEARN_MISSIONS = 500  # fewer than the offline bench's 1000: a run through the service is slow
JUDGED_MISSIONS = 300
SEED = 29
POLL_S = 0.2  # [s] wall between two reads of a running mission
SPACING_M = 4.0  # [m] at least between two robots' first places
READ_TRIES = 3  # a GET on a dropped connection is tried this many times in all
MAX_REFUSED = 20  # missions refused in a row for one robot before the bench gives up
ENDED = frozenset({"completed", "failed", "cancelled", "interrupted"})
TOLERANCE = 1e-4  # the service rounds its figures to 4 decimals
# the targets: skill share of the ceiling's, |mean P(late) - share late|, the worst
# judged bin's gap, and the p90 coverage's range
SKILL_SHARE = 0.8
MEAN_GAP = 0.03
BIN_GAP = 0.1
P90_COVERAGE = (0.85, 0.95)


@dataclass(frozen=True, slots=True)
class Outcome:
    """One mission as the service answered it and as it ended."""

    spec: MissionSpec  # from the start the service gave it, with its obstacles
    status: str
    p_late: float  # of its 201
    p90_s: float  # [s] of its 201
    lateness_s: float | None  # [s] as the service recorded it; None unless completed
    causes: tuple[tuple[str, float], ...]  # (cause, its share of the lateness [s]): the
    # cause "obstacle:<id>", "robot:<id>", "start", ... (GET /missions/{id}'s `causes`)


def mission_body(robot_id: str, spec: MissionSpec) -> dict[str, Any]:
    """The POST /missions body of `spec` on `robot_id`, from where the robot stands (the
    service plans from its pose: `start` is left out)."""
    body = mission_to_dict(spec)
    del body["start"]
    return {"robot_id": robot_id, **body}


def first_places(fab_map: FabMap, n: int, rng: random.Random) -> list[Pose]:
    """`n` free points of `fab_map` at least `SPACING_M` apart: where the robots begin."""
    places: list[Pose] = []
    while len(places) < n:
        x, y = random_free_point(fab_map, rng)
        if all(np.hypot(x - p.x, y - p.y) >= SPACING_M for p in places):
            places.append(Pose(x, y, 0.0))
    return places


def ceiling(specs: list[MissionSpec], fab_map: FabMap, rates: dict[str, float]) -> np.ndarray:
    """P(late) of each of `specs` forecast with the true distribution (`rates` [1/m] and
    the log-normal blocking time it was drawn with), `SAMPLES` draws, seeded by position."""
    known = ObstacleModel.known(ZoneGrid.of_map(fab_map), rates, BLOCKING_MEDIAN_S, BLOCKING_SIGMA)
    out = np.empty(len(specs))
    for k, spec in enumerate(specs):
        plan = plan_mission(MissionSpec(spec.start, spec.waypoints, spec.policy))
        out[k] = forecast(plan, fab_map, known, samples=SAMPLES, seed=k).p_late
    return out


def figures(p_late: np.ndarray, p90_s: np.ndarray, lateness_s: np.ndarray) -> dict[str, Any]:
    """The bench's own figures of forecasts against outcomes: Brier and skill, mean P(late),
    the reliability bins (`reliability`'s rows) and the p90 coverage."""
    late = (lateness_s > ON_TIME_TOLERANCE_S).astype(float)
    return {
        **brier_of(p_late, late),
        "mean_p_late": round(float(p_late.mean()), 4),
        "p90_coverage": round(float(np.mean(within_p90(lateness_s, p90_s))), 4),
        "reliability": reliability(p_late, late),
    }


def disagreements(own: dict[str, Any], served: dict[str, Any]) -> list[str]:
    """Where GET /history/forecast's `at_submit` (`served`) differs from the bench's own
    `figures` of the same forecasts and outcomes by more than `TOLERANCE`; empty: equal."""
    out = []
    pairs = [("missions", "n"), ("late_share", "late_share"), ("mean_p_late", "mean_p_late"),
             ("brier", "brier"), ("brier_climatology", "brier_climatology"),
             ("brier_skill", "brier_skill"), ("p90_coverage", "p90_coverage")]  # fmt: skip
    for mine, theirs in pairs:
        a, b = own[mine], served[theirs]
        if (a is None) != (b is None) or (a is not None and abs(a - b) > TOLERANCE):
            out.append(f"{theirs}: bench {a}, service {b}")
    shown = {round(b["p_low"], 2): b for b in served["bins"] if b["n"] > 0}
    rows = {round(float(r[0]), 2): r for r in own["reliability"]}
    for p_low in sorted(set(shown) | set(rows)):
        r, b = rows.get(p_low), shown.get(p_low)
        if r is None or b is None:
            out.append(f"bin {p_low}: bench n {r and r[4]}, service n {b and b['n']}")
            continue
        if (
            int(r[4]) != b["n"]
            or abs(float(r[2]) - b["mean_p_late"]) > TOLERANCE
            or abs(float(r[3]) - b["late_share"]) > TOLERANCE
        ):
            out.append(
                f"bin {p_low}: bench {r[2:]}, service {[b['mean_p_late'], b['late_share'], b['n']]}"
            )
    return out


def verdict(learned: dict[str, Any], ceiling_skill: float | None) -> dict[str, Any]:
    """The issue's targets, each with its figure and whether it is met."""
    skill = learned["brier_skill"]
    share = skill / ceiling_skill if skill is not None and ceiling_skill else None
    gap = abs(learned["mean_p_late"] - learned["late_share"])
    judged = [r for r in learned["reliability"] if int(r[4]) >= MIN_BIN_N]
    worst = max((abs(float(r[2]) - float(r[3])) for r in judged), default=0.0)
    low, high = P90_COVERAGE
    return {
        "skill_share_of_ceiling": None if share is None else round(share, 3),
        "skill_met": share is not None and share >= SKILL_SHARE,
        "mean_p_late_gap": round(gap, 4),
        "mean_met": gap <= MEAN_GAP,
        "worst_judged_bin_gap": round(worst, 4),
        "bins_met": worst <= BIN_GAP,
        "p90_met": low <= learned["p90_coverage"] <= high,
    }


class Driver:
    """Keeps each robot busy with one mission at a time (so no mission waits behind another
    and its deadline is its own), each drawn from where the robot stands, until `take`
    says no more; every answer and outcome is kept in `outcomes`."""

    def __init__(
        self, http: httpx.AsyncClient, fab_map: FabMap, rates: dict[str, float], seed: int
    ) -> None:
        self.http = http
        self.fab_map = fab_map
        self.grid = ZoneGrid.of_map(fab_map)
        self.rates = rates
        self.seed = seed
        self.refused: list[Any] = []  # the 422 answers' bodies

    async def run(self, robots: list[str], n: int, phase: int, speed: float) -> list[Outcome]:
        """`n` missions spread over `robots`; a mission that has not ended after five times
        its planned duration (wall, at `speed`) plus a minute is cancelled and kept so."""
        left = [n]
        outcomes: list[Outcome] = []

        def take() -> bool:
            left[0] -= 1
            return left[0] >= 0

        await asyncio.gather(
            *(self._robot(rid, k, phase, speed, take, outcomes) for k, rid in enumerate(robots))
        )
        return outcomes

    async def _read(self, path: str) -> Any:
        """GET `path`'s JSON, tried again on a dropped connection (one the server closed as
        it sat idle in the pool, as a loaded machine makes likelier): a read is idempotent."""
        for attempt in range(READ_TRIES):
            try:
                return (await self.http.get(path)).raise_for_status().json()
            except httpx.TransportError:
                if attempt == READ_TRIES - 1:
                    raise
                await asyncio.sleep(POLL_S)
        raise AssertionError("unreachable")

    async def _post(
        self, robot_id: str, rng: random.Random, draws: np.random.Generator
    ) -> tuple[MissionSpec, dict[str, Any]]:
        """A mission drawn from where `robot_id` stands, with its obstacles, and the 201;
        one the service refuses (422: its check of the map or of the legs) is counted in
        `refused` and another drawn."""
        for _ in range(MAX_REFUSED):
            got = await self._read(f"/robots/{robot_id}")
            pose = Pose(got["pose"]["x"], got["pose"]["y"], got["pose"]["theta"])
            mission = random_mission(self.fab_map, rng, pose)
            spec = with_obstacles(mission, self.grid, self.rates, draws)
            r = await self.http.post("/missions", json=mission_body(robot_id, spec))
            if r.status_code == 201:
                return spec, r.json()
            if r.status_code != 422:
                raise RuntimeError(f"POST /missions answered {r.status_code}: {r.text}")
            self.refused.append(r.json())
        raise RuntimeError(f"POST /missions refused {MAX_REFUSED} missions in a row: {r.text}")

    async def _robot(
        self,
        robot_id: str,
        k: int,
        phase: int,
        speed: float,
        take: Callable[[], bool],
        outcomes: list[Outcome],
    ) -> None:
        rng = random.Random(self.seed * 1000 + 10 * k + phase)
        draws = np.random.default_rng([self.seed, k, phase])
        while take():
            spec, created = await self._post(robot_id, rng, draws)
            s = created["start"]
            spec = MissionSpec(Pose(s["x"], s["y"], s["theta"]), spec.waypoints, spec.policy,
                               spec.disturbances)  # fmt: skip
            give_up = time.monotonic() + 60.0 + 5.0 * created["deadline_s"] / speed
            while True:
                await asyncio.sleep(POLL_S)
                m = await self._read(f"/missions/{created['id']}")
                if m["status"] in ENDED:
                    break
                if time.monotonic() > give_up:
                    cancel = await self.http.post(f"/missions/{created['id']}/cancel", json={})
                    if cancel.status_code not in (200, 409):  # 409: it ended meanwhile
                        raise RuntimeError(f"cancel answered {cancel.status_code}: {cancel.text}")
                    give_up = math.inf  # asked once
            fc = created["forecast"]
            outcomes.append(
                Outcome(
                    spec,
                    m["status"],
                    float(fc["p_late"]),
                    float(fc["lateness_p90_s"]),
                    m["lateness_s"] if m["status"] == "completed" else None,
                    tuple((c["cause"], float(c["lateness_share_s"])) for c in m["causes"]),
                )
            )


def alone(done: list[Outcome]) -> np.ndarray:
    """[s] the lateness of each of the missions run alone through the full simulation
    offline (no other robot, no wall clock), on every core."""
    cases = [Case(k, o.spec) for k, o in enumerate(done)]
    with ProcessPoolExecutor(max(1, min(os.cpu_count() or 1, 8))) as pool:
        return np.array(list(pool.map(_run, cases, chunksize=4)))


def of_kind(o: Outcome, kind: str) -> float:
    """[s] the share of `o`'s lateness owed to causes of `kind` ("obstacle", "robot",
    "start", "queue", "unknown")."""
    return sum(share for cause, share in o.causes if cause.split(":")[0] == kind)


def _causes(done: list[Outcome]) -> dict[str, Any]:
    """The judged missions' lateness [s] summed by the kind of its cause, and how many of the
    late ones owe some of it to another robot (traffic: the ceiling knows nothing of it) or
    none to an obstacle."""
    late = [o for o in done if o.lateness_s is not None and o.lateness_s > ON_TIME_TOLERANCE_S]
    kinds = sorted({c.split(":")[0] for o in done for c, _ in o.causes})
    return {
        "late": len(late),
        "lateness_s_by_cause": {k: round(sum(of_kind(o, k) for o in done), 1) for k in kinds},
        "late_with_a_robot_cause": sum(of_kind(o, "robot") > 0 for o in late),
        "late_without_an_obstacle_cause": sum(of_kind(o, "obstacle") <= 0 for o in late),
    }


def _skill(p_late: np.ndarray, late: np.ndarray) -> dict[str, Any]:
    b = brier_of(p_late, late)
    return {"late_share": b["late_share"], "brier_skill": b["brier_skill"]}


def served_run(
    rates: dict[str, float],
    learn: int = LEARN_MISSIONS,
    judged: int = JUDGED_MISSIONS,
    robots: int = ROBOTS,
    speed: float = SPEED,
    seed: int = SEED,
) -> dict[str, Any]:
    """A fresh `ontime serve` (paper map, a temporary database) with `robots` robots at
    `speed`: `learn` missions to learn from, then `judged` ones whose 201 forecasts are
    judged, against the ceiling and against GET /history/forecast over their window."""
    fab_map = load_map("paper")
    ids = [f"f{k}" for k in range(robots)]
    with (
        tempfile.TemporaryDirectory() as tmp,
        _serve(Path(tmp) / "f.db", "--speed", str(speed), "--map", "paper") as (base, _proc),
    ):

        async def drive() -> tuple[list[Outcome], dict[str, Any], dict[str, Any]]:
            async with httpx.AsyncClient(base_url=base, timeout=60) as http:
                for rid, pose in zip(
                    ids, first_places(fab_map, robots, random.Random(seed)), strict=True
                ):
                    body = {"id": rid, "pose": {"x": pose.x, "y": pose.y, "theta": 0.0}}
                    (await http.post("/robots", json=body)).raise_for_status()
                driver = Driver(http, fab_map, rates, seed)
                began = time.monotonic()
                workers = (await http.get("/healthz")).json()["workers"]
                learned = await driver.run(ids, learn, 0, speed)
                since = iso_from_unix(time.time())  # every learning mission has ended
                learned_s = time.monotonic() - began
                done = await driver.run(ids, judged, 1, speed)
                after = (await http.get("/healthz")).json()["workers"]
                served = (await http.get("/history/forecast", params={"since": since})).json()
                steps, on_time = periods_on_time(workers, after)
                run = {
                    "learn_wall_s": round(learned_s, 1),
                    "wall_s": round(time.monotonic() - began, 1),
                    "control_periods": steps,
                    "on_time_pct": on_time,
                    "learning_completed": sum(o.status == "completed" for o in learned),
                    "refused": len(driver.refused),
                }
                return done, served, run

        done, served, run = asyncio.run(drive())
    judged_ = [o for o in done if o.lateness_s is not None]
    p = np.array([o.p_late for o in judged_])
    p90 = np.array([o.p90_s for o in judged_])
    lateness = np.array([o.lateness_s for o in judged_], dtype=float)
    own = figures(p, p90, lateness)
    late = (lateness > ON_TIME_TOLERANCE_S).astype(float)
    top_p = ceiling([o.spec for o in judged_], fab_map, rates)
    top = {
        **brier_of(top_p, late),
        "mean_p_late": round(float(top_p.mean()), 4),
        "reliability": reliability(top_p, late),
    }
    # what the live fleet adds: the same forecasts against each mission run alone offline,
    # and against the lateness its obstacles alone caused in the service (its share)
    alone_s = alone(judged_)
    alone_late = (alone_s > ON_TIME_TOLERANCE_S).astype(float)
    by_obstacles = np.array([of_kind(o, "obstacle") > ON_TIME_TOLERANCE_S for o in judged_], float)
    return {
        "robots": robots,
        "speed": speed,
        "learned_from": learn,
        "judged_sent": judged,
        "judged": len(judged_),
        "not_completed": {
            s: sum(o.status == s for o in done) for s in sorted(ENDED - {"completed"})
        },
        **run,
        "learned": own,
        "ceiling": {k: top[k] for k in ("brier", "brier_skill", "mean_p_late", "reliability")},
        "targets": verdict(own, top["brier_skill"]),
        "causes": _causes(judged_),
        "alone_offline": {
            "agrees_on_late": round(float(np.mean(alone_late == late)), 4),
            "mean_served_minus_alone_s": round(float(np.mean(lateness - alone_s)), 2),
            "learned": _skill(p, alone_late),
            "ceiling": _skill(top_p, alone_late),
        },
        "late_by_its_obstacles_share": {
            "learned": _skill(p, by_obstacles),
            "ceiling": _skill(top_p, by_obstacles),
        },
        "history_forecast_disagrees": disagreements(own, served["at_submit"]),
    }


def bench_forecast_served(
    learn: int = LEARN_MISSIONS, judged: int = JUDGED_MISSIONS, continuous: bool = True
) -> dict[str, Any]:
    """`served_run` on the forecast bench's zoned distribution and, with `continuous`, on
    the one whose zone rates are drawn from a Gamma."""
    return on_both(lambda rates: served_run(rates, learn, judged), continuous)
