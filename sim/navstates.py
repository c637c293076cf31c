"""The navigator's states, and the margin each one leads to if nothing else happens."""

from __future__ import annotations

import enum

from sim import profiles
from sim.bypass import Bypass
from sim.control import Line
from sim.mission import MARGIN_DECIMALS, MissionRun
from sim.profiles import Limits
from sim.yielding import Yielder


class NavState(enum.StrEnum):
    """What the navigator is doing; the values are the `mode` of the telemetry
    (`sim.types.Mode`, which adds `idle` for a robot without a mission)."""

    FOLLOWING = "following"  # the planned profile
    RECOVERING = "recovering"  # a re-planned (max-limit) profile
    STOPPING = "stopping"  # for an obstacle ahead, at the protection distance
    WAITING = "waiting"  # for it to leave: no room to bypass it
    BYPASSING = "bypassing"  # it, in straight lines
    YIELDING = "yielding"  # short of a stretch another robot goes through first (traffic)
    DONE = "done"  # at the last waypoint, or cancelled


def update_margin(
    run: MissionRun,
    state: NavState,
    tau: float,
    sv: tuple[float, float] | None,
    yielder: Yielder,
    s_hold_m: float,
    bypass: Bypass | None,
    line: Line,
    rec: Limits,
) -> None:
    """Set `run`'s margin at mission time `tau` [s] from where `state` leads: `sv` is the
    leg profile's position [m] and speed [m/s] at `tau` when already known, `s_hold_m` [m]
    where a waiting robot stands on the leg, `bypass` the one under way on `line`."""
    plan = run.plan
    i = run.leg_i
    if state is NavState.FOLLOWING or state is NavState.RECOVERING:
        assert run.leg_profile is not None
        s, v = sv if sv is not None else run.leg_profile.at(tau)[:2]
        y = yielder.order
        if y is None or not (
            y.hold.leg - 1 > i or (y.hold.leg - 1 == i and s <= y.hold.s_m)
        ):  # from the plan alone: computed if it is read (`MissionRun.defer_margin`)
            run.defer_margin(tau, i, s, v)
            return
        # a yield decided ahead: the robot stands at its hold point until release
        t_go = max(yielder.release_tau(), tau)
        run.margin_s = min(
            plan.margin(tau, i, s, v), plan.margin(t_go, y.hold.leg - 1, y.hold.s_m, 0.0)
        )
    elif state is NavState.YIELDING:
        assert run.leg_profile is not None
        t_go = max(yielder.release_tau(), run.leg_profile.t_end, tau)
        run.margin_s = plan.margin(t_go, i, run.leg_profile.s_end, 0.0)
    elif state is NavState.STOPPING:
        assert run.leg_profile is not None
        t_stop = max(run.leg_profile.t_end, tau)
        run.margin_s = plan.margin(t_stop, i, run.leg_profile.s_end, 0.0)
    elif state is NavState.WAITING:
        run.margin_s = plan.margin(tau, i, s_hold_m, 0.0)
    elif state is NavState.BYPASSING and bypass is not None:
        run.margin_s = plan.margin(
            tau + _bypass_left_s(bypass, line, rec, tau), i, bypass.s_pass, 0.0
        )
    # A recovery that ends exactly on time has no margin left in its last deceleration
    # at d_max: zero, which rounding error must not turn into "late".
    run.margin_s = round(run.margin_s, MARGIN_DECIMALS) + 0.0


def _bypass_left_s(bp: Bypass, line: Line, rec: Limits, tau: float) -> float:
    """[s] least time until the bypass `bp` is back on the leg: the rest of `line`, then
    the lines of its stages still to come at the recommended limits."""
    rest = max(line.profile.t_end - tau, 0.0)
    if bp.stage == "aside":
        rest += profiles.t_min(max(bp.s_pass - bp.s_start, 0.3), rec)
    if bp.stage in ("aside", "forward"):
        rest += profiles.t_min(abs(bp.e_target), rec)
    return rest
