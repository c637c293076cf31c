"""`ontime simulate MISSION.json`: one mission run offline, faster than real time."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def add_parser(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "simulate",
        help="run one mission, or a fleet of robots in one world, offline",
        description=(
            "Run one mission, or a fleet file's robots and missions in one shared world, "
            "offline on a fab map: the dynamic model, controller, sensors, lasers, navigator "
            "and traffic rules, faster than real time. Exit status 2 on a bad file."
        ),
    )
    p.add_argument(
        "mission",
        type=Path,
        help="JSON file: one mission (start, waypoints, policy, disturbances), or a fleet "
        "(robots with their starts, and missions queued on them by robot_id)",
    )
    p.add_argument("--map", default="paper", help="built-in map name or a map JSON file")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--out", type=Path, help="write path, profile and margin figures here")
    p.add_argument("--seed", type=int, default=0, help="seed of the sensor noise")
    p.add_argument(
        "--forecast",
        action="store_true",
        help="what-if instead of a run: the mission's plan and its forecast (P(late) and "
        "lateness quantiles over obstacles drawn from the fab's obstacle model), as "
        "POST /missions?dry_run=true answers it; the file's scripted disturbances are not "
        "part of it",
    )
    p.add_argument("--samples", type=int, default=1000, help="draws of the forecast (default 1000)")
    p.set_defaults(handler=run)


def fail(message: str) -> int:
    print(f"ontime: {message}", file=sys.stderr)
    return 2


def result_json(result: Any) -> dict[str, Any]:
    return {
        "final_lateness_s": round(result.final_lateness_s, 3),
        "legs": [
            {k: (round(v, 3) if isinstance(v, float) else v) for k, v in leg.items()}
            for leg in result.legs
        ],
        "obstacles": result.obstacles,
        "timeline": result.timeline,
    }


def run(args: argparse.Namespace) -> int:
    from service.schemas import mission_from_dict
    from service.schemas.fleetfile import is_fleet_file
    from sim.fabmap import load_map
    from sim.planning import PlanError, check_on_map, plan_mission
    from sim.runner import simulate

    try:
        data = json.loads(args.mission.read_text())
    except OSError as exc:
        return fail(f"cannot read {args.mission}: {exc.strerror}")
    except json.JSONDecodeError as exc:
        return fail(f"{args.mission} is not valid JSON: {exc.msg} at line {exc.lineno}")
    try:
        fab_map = load_map(args.map)
    except (OSError, ValueError) as exc:
        return fail(str(exc))
    if is_fleet_file(data):
        return run_fleet(args, data, fab_map)
    try:
        spec = mission_from_dict(data)
        plan_mission(spec)
        problems = check_on_map(spec, fab_map)
        if problems:
            raise PlanError(problems)
    except PlanError as exc:
        lines = "\n".join(f"  - {p.message}" for p in exc.problems)
        return fail(f"{args.mission} cannot be run:\n{lines}")
    if args.forecast:
        return run_forecast(args, spec, fab_map)
    result = simulate(spec, fab_map, seed=args.seed, keep_path=False)
    if args.out:
        from cli import figures

        figures.all_figures([(args.mission.stem, result)], fab_map, args.out)
    if args.json:
        json.dump(result_json(result), sys.stdout)
        print()
        return 0
    print(f"final lateness: {result.final_lateness_s:.2f} s")
    print(f"{'leg':>4} {'planned end [s]':>16} {'actual end [s]':>15} {'lateness [s]':>13}")
    for leg in result.legs:
        print(
            f"{leg['index']:>4} {leg['planned_end_s']:>16.2f} {leg['actual_end_s']:>15.2f} "
            f"{leg['lateness_s']:>13.2f}"
        )
    for o in result.obstacles:
        print(f"obstacle at {o['at_s']:.1f} s: {o['action']}, delay {o['delay_s']} s")
    if args.out:
        print(f"figures in {args.out}")
    return 0


def run_forecast(args: argparse.Namespace, spec: Any, fab_map: Any) -> int:
    """`--forecast`: the plan and its forecast, with the obstacle model of the map's zones
    on the paper's prior (no history offline)."""
    from sim.forecast import forecast
    from sim.obstacle_model import ObstacleModel
    from sim.planning import plan_mission
    from sim.types import MissionSpec
    from sim.zones import ZoneGrid

    if args.samples < 1:
        return fail(f"--samples must be at least 1; got {args.samples}")
    plan = plan_mission(MissionSpec(spec.start, spec.waypoints, spec.policy))
    model = ObstacleModel(ZoneGrid.of_map(fab_map))
    f = forecast(plan, fab_map, model, samples=args.samples, seed=args.seed)
    legs = [
        {
            "index": lp.index,
            "distance_m": round(lp.distance_m, 3),
            "duration_s": lp.duration_s,
            "t_min_s": round(lp.t_min_s, 2),
            "planned_end_s": round(lp.planned_end_s, 3),
        }
        for lp in plan.legs
    ]
    model_text = "the paper's prior in every zone (offline: no history)"
    answer = {
        "legs": legs,
        "deadline_s": round(plan.deadline_s, 3),
        "margin_s": round(plan.margin_start_s, 3),
        "forecast": f.public(),
        "model": model_text,
    }
    if args.json:
        json.dump(answer, sys.stdout)
        print()
        return 0
    print(f"deadline {plan.deadline_s:.2f} s after the start, margin {plan.margin_start_s:.2f} s")
    for leg in legs:
        print(
            f"leg {leg['index']}: {leg['distance_m']:.2f} m, ends at {leg['planned_end_s']:.2f} s"
        )
    pub = f.public()
    print(
        f"P(late) {pub['p_late']:.3f}, lateness p50 {pub['lateness_p50_s']:.2f} s, "
        f"p90 {pub['lateness_p90_s']:.2f} s ({pub['samples']} draws; {model_text})"
    )
    return 0


def fleet_json(result: Any) -> dict[str, Any]:
    """The `--json` answer of a fleet file."""
    return {
        "robots": {
            rid: {
                "final_lateness_s": o.final_lateness_s,
                "missions": o.missions,
                "delays": o.delays,
                "timeline": o.timeline,
            }
            for rid, o in result.robots.items()
        },
        "min_clearance_m": round(result.min_clearance_m, 3),
        "collisions": result.collisions,
        "deadlocks": result.deadlocks,
    }


def run_fleet(args: argparse.Namespace, data: object, fab_map: Any) -> int:
    from service.schemas.fleetfile import fleet_from_dict
    from sim.fleetrun import simulate_fleet
    from sim.planning import PlanError

    try:
        spec = fleet_from_dict(data)
    except PlanError as exc:
        lines = "\n".join(f"  - {p.message}" for p in exc.problems)
        return fail(f"{args.mission} cannot be run:\n{lines}")
    for r in spec.robots:
        if not fab_map.is_free(r.start.x, r.start.y):
            return fail(
                f"{args.mission}: robot {r.id!r} starts at ({r.start.x:g}, {r.start.y:g}), "
                f"inside a fixture or outside the map {fab_map.name!r}"
            )
    result = simulate_fleet(spec, fab_map, seed=args.seed)
    if args.out:
        from cli import figures

        figures.fleet_figure(result, fab_map, args.out)
    if args.json:
        json.dump(fleet_json(result), sys.stdout)
        print()
        return 0
    print(f"{'robot':<12} {'missions':>8} {'final lateness [s]':>19}  delays by cause")
    for rid, o in result.robots.items():
        causes = ", ".join(f"{d['cause']} {d['lateness_share_s']:.2f} s" for d in o.delays)
        print(f"{rid:<12} {len(o.missions):>8} {o.final_lateness_s:>19.2f}  {causes or '-'}")
    print(f"least clearance between footprints: {fleet_json(result)['min_clearance_m']} m")
    print(f"collisions: {len(result.collisions)}, deadlocks: {len(result.deadlocks)}")
    if args.out:
        print(f"figures in {args.out}")
    return 0
