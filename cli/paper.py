"""`ontime paper`: the paper's four scenarios (section 5) beside the paper's own figures."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def add_parser(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "paper",
        help="run the paper's four scenarios and print its table beside ours",
        description=(
            "Run the paper's mission (0,0) -> (50,50) -> (90,0) -> (150,1), 60 s a leg, in "
            "its four scenarios on the paper map, and compare with the paper's figures."
        ),
    )
    p.add_argument("--json", action="store_true", help="print the comparison as one JSON object")
    p.add_argument("--out", type=Path, help="write figures 4-7 as PNG files here")
    p.add_argument("--map", default="paper", help="built-in map name or a map JSON file")
    p.add_argument("--policy", choices=("asap", "deadline"), default="asap")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(handler=run)


def compare(
    map_name: str = "paper", policy: str = "asap", seed: int = 0
) -> tuple[dict[str, Any], list[Any]]:
    """The comparison object of `ontime paper --json`, and the runs behind it."""
    from service.schemas import mission_to_dict
    from sim import profiles
    from sim.fabmap import load_map
    from sim.profiles import Limits
    from sim.runner import simulate
    from sim.scenarios import PAPER_FINAL_DELAY_S, PAPER_T_MIN_S, paper_mission

    fab_map = load_map(map_name)
    runs = []
    scenarios = []
    for n in (1, 2, 3, 4):
        spec = paper_mission(n, policy)
        r = simulate(spec, fab_map, seed=seed, keep_path=False)
        runs.append((f"scenario {n}", r))
        scenarios.append(
            {
                "id": n,
                "final_delay_s": round(r.final_lateness_s, 2),
                "paper_final_delay_s": PAPER_FINAL_DELAY_S[n],
                "leg_delays_s": [round(leg["lateness_s"], 2) for leg in r.legs],
                "obstacles": r.obstacles,
                "max_tracking_error_m": round(r.max_tracking_error_m, 4),
                "peak_speed_mps": round(r.peak_speed_mps, 3),
                "margin_start_s": round(r.plan.margin_start_s, 2),
                "mission": mission_to_dict(spec),
            }
        )
    plan = runs[0][1].plan
    paper_v = Limits(1.30, 0.35, 0.35)
    legs = [
        {
            "index": lp.index,
            "distance_m": round(lp.distance_m, 3),
            "duration_s": lp.duration_s,
            "t_min_s": round(lp.t_min_s, 2),
            "t_min_paper_s": PAPER_T_MIN_S[i],
            "t_min_v130_s": round(profiles.t_min(lp.distance_m, paper_v), 2),
            "t_min_max_s": round(lp.t_min_max_s, 2),
        }
        for i, lp in enumerate(plan.legs)
    ]
    return {"legs": legs, "scenarios": scenarios}, runs


def run(args: argparse.Namespace) -> int:
    from sim.fabmap import load_map

    try:
        fab_map = load_map(args.map)
    except (OSError, ValueError) as exc:
        print(f"ontime: {exc}", file=sys.stderr)
        return 2
    data, runs = compare(args.map, args.policy, args.seed)
    if args.out:
        from cli import figures

        figures.all_figures(runs, fab_map, args.out)
    if args.json:
        json.dump(data, sys.stdout)
        print()
        return 0
    print("t_min per leg [s] (recommended limits v=1.36, a=d=0.35):")
    print(
        f"{'leg':>4} {'distance [m]':>13} {'ours':>7} {'paper':>7} {'ours @1.30':>11} {'@max':>7}"
    )
    for leg in data["legs"]:
        print(
            f"{leg['index']:>4} {leg['distance_m']:>13.2f} {leg['t_min_s']:>7.2f} "
            f"{leg['t_min_paper_s']:>7.1f} {leg['t_min_v130_s']:>11.2f} {leg['t_min_max_s']:>7.2f}"
        )
    print("\nfinal delay per scenario [s]:")
    print(f"{'scenario':>9} {'ours':>7} {'paper':>7}  obstacles (action, delay)")
    for sc in data["scenarios"]:
        obs = ", ".join(
            f"{o['at_s']:.0f} s {o['action']} {o['delay_s']:.1f} s" for o in sc["obstacles"]
        )
        print(f"{sc['id']:>9} {sc['final_delay_s']:>7.2f} {sc['paper_final_delay_s']:>7.1f}  {obs}")
    if args.out:
        print(f"\nfigures 4-7 in {args.out}")
    return 0
