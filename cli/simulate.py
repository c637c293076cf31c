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
        help="run one mission offline (the POST /missions body as a JSON file)",
        description=(
            "Run one mission offline on a fab map: the dynamic model, controller, sensors, "
            "lasers and navigator, faster than real time. Exit status 2 on a bad file."
        ),
    )
    p.add_argument("mission", type=Path, help="JSON file: start, waypoints, policy, disturbances")
    p.add_argument("--map", default="paper", help="built-in map name or a map JSON file")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--out", type=Path, help="write path, profile and margin figures here")
    p.add_argument("--seed", type=int, default=0, help="seed of the sensor noise")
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
    try:
        spec = mission_from_dict(data)
        plan_mission(spec)
        problems = check_on_map(spec, fab_map)
        if problems:
            raise PlanError(problems)
    except PlanError as exc:
        lines = "\n".join(f"  - {p.message}" for p in exc.problems)
        return fail(f"{args.mission} cannot be run:\n{lines}")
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
