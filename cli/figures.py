"""The paper's figures 4-7 as PNG files, from offline runs (matplotlib, no display)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Polygon

from sim.fabmap import FabMap
from sim.fleetrun import FleetResult
from sim.runner import RunResult

Runs = Sequence[tuple[str, RunResult]]


def _draw_map(ax: Axes, fab_map: FabMap) -> None:
    for rect in fab_map.fixtures:
        ax.add_patch(
            Polygon(rect.corners(), closed=True, facecolor="#d8d8d8", edgecolor="#a0a0a0", lw=0.5)
        )


def _route(result: RunResult) -> tuple[list[float], list[float]]:
    legs = result.plan.legs
    xs = [legs[0].start.x] + [lp.end.x for lp in legs]
    ys = [legs[0].start.y] + [lp.end.y for lp in legs]
    return xs, ys


def paths(runs: Runs, fab_map: FabMap, out: Path) -> Path:
    """Fig. 4: the path y(x) driven in each run, over the map and the planned route."""
    fig, ax = plt.subplots(figsize=(11, 4.8))
    _draw_map(ax, fab_map)
    xs, ys = _route(runs[0][1])
    ax.plot(xs, ys, "k--", lw=0.8, label="planned route")
    for label, r in runs:
        ax.plot(r.timeline["x"], r.timeline["y"], lw=1.2, label=label)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal")
    xmin, ymin, xmax, ymax = fab_map.bounds
    ax.set_xlim(max(xmin, min(xs) - 8), min(xmax, max(xs) + 8))
    ax.set_ylim(max(ymin, min(ys) - 8), min(ymax, max(ys) + 8))
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("Paths y(x) with and without obstacles (equipment in grey)")
    return _save(fig, out / "fig4_paths.png")


def _progress(r: RunResult) -> list[float]:
    """p(t): distance driven along the reference, integral of v_ref [m]."""
    t, v = r.timeline["t_s"], r.timeline["v_ref_mps"]
    p = [0.0]
    for i in range(1, len(t)):
        p.append(p[-1] + 0.5 * (v[i] + v[i - 1]) * (t[i] - t[i - 1]))
    return p


def profiles(runs: Runs, out: Path) -> Path:
    """Fig. 5: reference speed v(t) and position profile p(t) of every run."""
    fig, (ax_v, ax_p) = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    for label, r in runs:
        ax_v.plot(r.timeline["t_s"], r.timeline["v_ref_mps"], lw=1.1, label=label)
        ax_p.plot(r.timeline["t_s"], _progress(r), lw=1.1, label=label)
    plan = runs[0][1].plan
    for lp in plan.legs:
        for ax in (ax_v, ax_p):
            ax.axvline(lp.planned_end_s, color="#999", lw=0.6, ls=":")
    ax_v.axhline(1.36, color="#2a7", lw=0.7, ls="--", label="v_rec")
    ax_v.axhline(1.8, color="#c33", lw=0.7, ls="--", label="v_max")
    ax_v.set_ylabel("v_ref [m/s]")
    ax_p.set_ylabel("p [m]")
    ax_p.set_xlabel("t [s]")
    ax_v.legend(fontsize=8, ncol=3)
    ax_v.set_title("Reference velocity v(t) and position p(t); dotted: planned leg ends")
    return _save(fig, out / "fig5_profiles.png")


def xy_of_t(runs: Runs, out: Path) -> Path:
    """Fig. 6: x(t) and y(t) of every run."""
    fig, (ax_x, ax_y) = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    for label, r in runs:
        ax_x.plot(r.timeline["t_s"], r.timeline["x"], lw=1.1, label=label)
        ax_y.plot(r.timeline["t_s"], r.timeline["y"], lw=1.1, label=label)
    ax_x.set_ylabel("x [m]")
    ax_y.set_ylabel("y [m]")
    ax_y.set_xlabel("t [s]")
    ax_x.legend(fontsize=8)
    ax_x.set_title("x(t) and y(t)")
    return _save(fig, out / "fig6_xy.png")


def margins(runs: Runs, out: Path) -> Path:
    """Fig. 7: the compensable-delay margin over time; below zero the robot will be late."""
    fig, ax = plt.subplots(figsize=(10, 4.5))
    for label, r in runs:
        t = r.timeline["t_s"]
        m = [float("nan") if v is None else v for v in r.timeline["margin_s"]]
        ax.plot(t, m, lw=1.2, label=f"{label} (final lateness {r.final_lateness_s:.1f} s)")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("margin [s]")
    ax.set_title("Compensable-delay margin: deadline - (t + T_rem at the max limits)")
    ax.legend(fontsize=8)
    return _save(fig, out / "fig7_margin.png")


def fleet_figure(result: FleetResult, fab_map: FabMap, out: Path) -> Path:
    """A fleet run: every robot's path on the map (start a circle, end a square), and each
    robot's margin over world time, its yields shaded."""
    out.mkdir(parents=True, exist_ok=True)
    fig, (ax, am) = plt.subplots(2, 1, figsize=(11, 9), height_ratios=(3, 2))
    _draw_map(ax, fab_map)
    xs_all: list[float] = []
    ys_all: list[float] = []
    for rid, o in result.robots.items():
        xs, ys = o.timeline["x"], o.timeline["y"]
        if not xs:
            continue
        (line,) = ax.plot(xs, ys, lw=1.2, label=rid)
        ax.plot(xs[0], ys[0], "o", color=line.get_color(), ms=5)
        ax.plot(xs[-1], ys[-1], "s", color=line.get_color(), ms=5)
        xs_all += xs
        ys_all += ys
        t = o.timeline["t_s"]
        m = [float("nan") if v is None else v for v in o.timeline["margin_s"]]
        am.plot(
            t, m, lw=1.1, color=line.get_color(), label=f"{rid} ({o.final_lateness_s:.1f} s late)"
        )
        yielding = [mode == "yielding" for mode in o.timeline["mode"]]
        if any(yielding):
            am.fill_between(
                t, 0, 1, where=yielding, color=line.get_color(), alpha=0.15,
                transform=am.get_xaxis_transform(), linewidth=0,
            )  # fmt: skip
    xmin, ymin, xmax, ymax = fab_map.bounds
    if xs_all:
        ax.set_xlim(max(xmin, min(xs_all) - 8), min(xmax, max(xs_all) + 8))
        ax.set_ylim(max(ymin, min(ys_all) - 8), min(ymax, max(ys_all) + 8))
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    clear = result.min_clearance_m
    ax.set_title(
        f"Fleet paths (least clearance {clear:.2f} m, {len(result.collisions)} collisions, "
        f"{len(result.deadlocks)} rings of waits)"
    )
    ax.legend(loc="upper right", fontsize=7, ncol=2)
    am.axhline(0.0, color="k", lw=0.8)
    am.set_xlabel("world time [s]")
    am.set_ylabel("margin [s]")
    am.set_title("Margins (shaded: yielding)")
    am.legend(fontsize=7, ncol=2)
    return _save(fig, out / "fleet.png")


def reliability_figure(
    bins: Sequence[Sequence[float]],
    p_late: Sequence[float],
    figures: dict[str, Any],
    out: Path,
    min_n: int = 30,
) -> Path:
    """The forecast's reliability diagram: observed frequency of lateness against the
    forecast P(late) per bin (the diagonal is perfect calibration, the band is +-0.1), and
    how the forecasts spread (the histogram below)."""
    out.mkdir(parents=True, exist_ok=True)
    fig, (ax, hx) = plt.subplots(
        2, 1, figsize=(6.4, 7.2), gridspec_kw={"height_ratios": [3, 1]}, sharex=True
    )
    ax.fill_between([0, 1], [-0.1, 0.9], [0.1, 1.1], color="0.9", label="within 0.1")
    ax.plot([0, 1], [0, 1], color="0.5", lw=1, ls="--", label="perfect calibration")
    xs = [b[2] for b in bins]
    ys = [b[3] for b in bins]
    ax.plot(xs, ys, "-", color="tab:blue", lw=1)
    judged = [b for b in bins if b[4] >= min_n]
    small = [b for b in bins if b[4] < min_n]
    ax.scatter([b[2] for b in judged], [b[3] for b in judged], color="tab:blue", zorder=3,
               label=f"forecast vs full simulation (bins of {min_n}+ missions)")  # fmt: skip
    ax.scatter([b[2] for b in small], [b[3] for b in small], facecolors="white", zorder=3,
               edgecolors="tab:blue", label=f"bins of fewer than {min_n}: not judged")  # fmt: skip
    for b in bins:
        ax.annotate(f"n={int(b[4])}", (b[2], b[3]), textcoords="offset points", xytext=(6, -10),
                    fontsize=8)  # fmt: skip
    base = figures["late_share"]
    ax.axhline(base, color="tab:orange", lw=1, ls=":", label=f"climatology ({base:.2f})")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_ylabel("observed share late")
    ax.set_title(
        f"{figures['missions']} missions, paper map: Brier {figures['brier']:.3f}, "
        f"climatology {figures['brier_climatology']:.3f}, skill {figures['brier_skill']:.2f}",
        fontsize=10,
    )
    ax.legend(loc="upper left", fontsize=8)
    hx.hist(list(p_late), bins=20, range=(0, 1), color="tab:blue", alpha=0.7)
    hx.set_xlabel("forecast P(late)")
    hx.set_ylabel("missions")
    return _save(fig, out / "forecast-reliability.png")


def all_figures(runs: Runs, fab_map: FabMap, out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    return [paths(runs, fab_map, out), profiles(runs, out), xy_of_t(runs, out), margins(runs, out)]


def _save(fig: Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
