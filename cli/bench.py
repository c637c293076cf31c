"""`ontime bench`: the benchmarks, as figures (recorded in BENCHMARKS.md, never in tests)."""

from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import os
import platform
import sys
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

# section name -> (module, function); a section whose module is not there is skipped
SECTIONS = {
    "sim": ("cli.benchmarks.sim", "bench_sim"),
    "batch": ("cli.benchmarks.batch", "bench_batch"),
    "workers": ("cli.benchmarks.workers", "bench_workers"),
    "service": ("cli.benchmarks.service", "bench_service"),
    "viewers": ("cli.benchmarks.viewers", "bench_viewers"),
    "web": ("cli.benchmarks.dashboard", "bench_dashboard"),
    "pipe": ("cli.benchmarks.pipe", "bench_pipe"),
    "traffic": ("cli.benchmarks.traffic", "bench_traffic"),
    "traffic_scale": ("cli.benchmarks.traffic_scale", "bench_traffic_scale"),
    "forecast": ("cli.benchmarks.forecast", "bench_forecast"),
    "forecast_learned": ("cli.benchmarks.forecast_learned", "bench_forecast_learned"),
    "forecast_served": ("cli.benchmarks.forecast_served", "bench_forecast_served"),
    "world": ("cli.benchmarks.world", "bench_world"),
    "history": ("cli.benchmarks.history", "bench_history"),
    "history_scale": ("cli.benchmarks.history_scale", "bench_history_scale"),
    "calibration": ("cli.benchmarks.calibration", "bench_calibration"),
    "scale": ("cli.benchmarks.scale", "bench_scale"),
    "startup": ("cli.benchmarks.startup", "bench_startup"),
    "vda5050": ("cli.benchmarks.vda5050", "bench_vda5050"),
    "ray": ("cli.benchmarks.ray_transport", "bench_ray"),
}
DRAWS = frozenset({"forecast"})  # sections that draw a figure into --out
# sections run only when named with --only (history_scale builds a 2 GB file for ~15 min;
# startup builds a history of 10 robots x 30 days and starts the service on it;
# forecast_served drives a live service through 1600 missions for ~40 min)
# vda5050 needs mosquitto and the npm packages of tests/vda5050 (`make vda5050`)
# ray needs ontime[ray], and starts a local Ray instance: run it in a network namespace
NAMED_ONLY = frozenset({"history_scale", "startup", "forecast_served", "vda5050", "ray"})


def add_parser(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "bench", help="run the benchmarks and print their figures"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--only", choices=sorted(SECTIONS), action="append", help="run only this section"
    )
    p.add_argument(
        "--out", type=Path, help="directory for the figures of the sections that draw one"
    )
    p.add_argument(
        "--profile-step",
        action="store_true",
        help="print where a simulated control period spends its time (cProfile, own time)",
    )
    p.set_defaults(handler=run)


def machine() -> dict[str, Any]:
    return {
        "date": datetime.now(UTC).strftime("%Y-%m-%d"),
        "python": platform.python_version(),
        "cpu": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "system": platform.platform(),
    }


def run(args: argparse.Namespace) -> int:
    if args.profile_step:
        from cli.benchmarks.sim import profile_step

        print("share of the time of scenario 4 spent in each function itself (cProfile):")
        for name, share in profile_step():
            print(f"  {share:5.1f} %  {name}")
        return 0
    out: dict[str, Any] = {"machine": machine()}
    for name in args.only or [n for n in SECTIONS if n not in NAMED_ONLY]:
        module, fn = SECTIONS[name]
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError:
            continue
        print(f"running {name} ...", file=sys.stderr, flush=True)
        # what a section's libraries print (viser's banner) must not mix into the figures
        with contextlib.redirect_stdout(sys.stderr):
            kwargs = {"out": args.out} if name in DRAWS and args.out is not None else {}
            out[name] = getattr(mod, fn)(**kwargs)
    if args.json:
        json.dump(out, sys.stdout)
        print()
        return 0
    for section, figures in out.items():
        print(f"[{section}]")
        for key, value in figures.items():
            print(f"  {key}: {value}")
    return 0
