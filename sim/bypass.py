"""A bypass of an obstacle the robot stopped for: the side it passes on (paper section 3.3),
the three straight lines it drives in the leg's frame (aside, forward past the obstacle,
back onto the leg), held for anyone who steps into them, and the watch that the way has
been seen clear before it goes on.

The navigator (`sim.navigator`) owns the `Bypass` under way and the `ClearWatch`; these
functions change them and answer with the line to drive.
"""

from __future__ import annotations

from dataclasses import dataclass

from sim import lookout, profiles
from sim.control import Line
from sim.events import BypassHeld, BypassResumed, BypassStage, NavEvent
from sim.fabmap import FabMap
from sim.mission import Encounter
from sim.params import NavParams, SimConfig
from sim.placement import half_extents
from sim.planning import LegPlan
from sim.profiles import Limits
from sim.sensors import Hits
from sim.types import Action

RESTOP_M = 0.05  # [m] a near face seen this much closer than before re-plans the approach


@dataclass(slots=True)
class Bypass:
    """A bypass under way, in the leg's path frame (s along it, e to its left)."""

    side: int  # +1 left, -1 right
    e_target: float  # [m] lateral offset of the robot's centre while passing
    s_start: float  # [m] along the leg where the robot stepped aside
    s_pass: float  # [m] along the leg where it steps back
    stage: BypassStage
    held: bool = False  # stopped on the current line: something stepped into it
    end_blocked: bool = False  # beside the waypoint, which something unexpected occupies


@dataclass(slots=True)
class ClearWatch:
    """Since when the way has been seen clear (a person may fall between two beams for one
    scan: one clear scan is not enough to go on)."""

    since_s: float | None = None  # [s] mission time of the first clear scan in a row

    def seen_clear(self, tau: float, hit: float | None, clear_s: float) -> bool:
        """Whether the way, clear at `tau` when `hit` is None, has been seen clear for
        `clear_s` [s]; once it has, the watch starts again."""
        if hit is not None:
            self.since_s = None
            return False
        if self.since_s is None:
            self.since_s = tau
        if tau - self.since_s >= clear_s - 1e-9:
            self.since_s = None
            return True
        return False


def note_seen(
    hits: Hits,
    lp: LegPlan,
    enc: Encounter,
    bp: Bypass | None,
    theta_rad: float,
    config: SimConfig,
) -> None:
    """Add to `enc.seen` the fab's obstacles the lasers see in the way the robot deals
    with: from the near face of the one it met to past the stretch a bypass of it sweeps
    (or past the pass point of `bp`, once seen further); the robot's heading `theta_rad`."""
    if not hits.sources:
        return
    nav = config.nav
    half_along, half_across = half_extents(config.robot, lp.heading_rad, theta_rad)
    s_far = enc.s_near + lookout.ASSUMED_DEPTH_M + nav.clearance_m + 2 * half_along
    if bp is not None:
        s_far = max(s_far, bp.s_pass + half_along)
    s_far = min(s_far, lp.distance_m + half_along + nav.protection_m)
    enc.seen |= lookout.obstacles_in_way(
        hits, lp, enc.s_near - RESTOP_M, s_far, half_across, nav, enc.seen
    )


def choose_side(
    hits: Hits,
    fab_map: FabMap,
    lp: LegPlan,
    s_robot: float,
    obs: Encounter,
    half_along: float,
    half_across: float,
    nav: NavParams,
) -> tuple[Action, float]:
    """Stopped at `s_robot` [m] before `obs`: bypass on the left if it fits, else on the
    right, else wait; and the lateral offset [m] to pass at. The obstacle's lateral extent
    (`obs.e_lo`, `obs.e_hi`) is taken from this scan when the scan shows it."""
    pts = lookout.leg_points(hits, lp)
    if pts is None:
        return "wait", 0.0
    side_reach = nav.max_bypass_offset_m + half_across + 1.0
    extent = lookout.body_extent(pts, hits.gaps_m, obs.s_near, side_reach)
    if extent is not None:
        obs.e_lo, obs.e_hi = extent
    return lookout.choose_bypass(
        pts, fab_map, lp, s_robot, obs.s_near, obs.e_lo, obs.e_hi,
        half_along, half_across, nav,
    )  # fmt: skip


def begin(
    action: Action,
    e_target: float,
    lp: LegPlan,
    s_robot: float,
    line: Line,
    rec: Limits,
    tau: float,
) -> tuple[Bypass, Line]:
    """The bypass `action` decided at rest at `s_robot` [m], and its first line: aside, to
    the lateral offset `e_target` [m]."""
    side = 1 if action == "bypass_left" else -1
    bp = Bypass(side, e_target, s_robot, s_robot, "aside")
    return bp, segment(lp, line, s_robot, 0.0, s_robot, e_target, rec, tau)


def segment(
    lp: LegPlan,
    line: Line,
    s0: float,
    e0: float,
    s1: float,
    e1: float,
    rec: Limits,
    tau: float,
    v0: float = 0.0,
) -> Line:
    """A straight bypass segment from (s0, e0) to (s1, e1) [m] in the leg frame, at the
    recommended limits, the heading held where `line` has it at `tau`."""
    theta = line.at(tau).theta
    return Line.offset(lp, s0, e0, s1, e1, theta, rec, tau, v0)


def advance(
    bp: Bypass,
    obs: Encounter,
    lp: LegPlan,
    line: Line,
    tau: float,
    hits: Hits | None,
    watch: ClearWatch,
    config: SimConfig,
    events: list[NavEvent],
) -> Line | None:
    """One period of the bypass `bp` of `obs`, on `line`: the line to drive on (`line`
    itself while nothing changes), or None once the robot is back on the leg, at
    `bp.s_pass`."""
    half_along, _ = half_extents(config.robot, lp.heading_rad, line.theta0)
    if hits is not None and _hold_for_blocker(hits, line, bp, tau, watch, config, events):
        return line
    if bp.held:
        return line
    if bp.stage == "forward" and hits is not None:
        line = _past_far_side(bp, obs, lp, line, tau, hits, half_along, config)
    if tau < line.profile.t_end:
        return line
    return _next_stage(bp, obs, lp, line, tau, hits, watch, half_along, config, events)


def _past_far_side(
    bp: Bypass,
    obs: Encounter,
    lp: LegPlan,
    line: Line,
    tau: float,
    hits: Hits,
    half_along: float,
    config: SimConfig,
) -> Line:
    """Forward beside the obstacle: on further, from where the robot is, once its far side
    is seen further on than the pass point."""
    s_far = lookout.far_side(hits, lp, obs.s_near, obs.e_lo, obs.e_hi)
    if s_far is None:
        return line
    s_pass = s_far + config.nav.clearance_m + half_along
    s_pass = min(s_pass, lp.distance_m)
    if not s_pass > bp.s_pass + 0.02:
        return line
    s_now, v_now, _ = line.profile.at(tau)
    bp.s_pass = s_pass
    further = segment(
        lp, line, bp.s_start + s_now, bp.e_target, s_pass, bp.e_target, config.rec, tau, v_now
    )
    bp.s_start = bp.s_start + s_now
    return further


def _next_stage(
    bp: Bypass,
    obs: Encounter,
    lp: LegPlan,
    line: Line,
    tau: float,
    hits: Hits | None,
    watch: ClearWatch,
    half_along: float,
    config: SimConfig,
    events: list[NavEvent],
) -> Line | None:
    """At the end of `line`: the bypass's next line (forward past the obstacle, then back
    onto the leg), `line` while the waypoint it steps back beside is blocked, None after the
    last."""
    rec = config.rec
    if bp.stage == "aside":
        bp.stage = "forward"
        s_pass = min(obs.s_near + 0.3 + config.nav.clearance_m + half_along, lp.distance_m)
        bp.s_pass = s_pass
        return segment(lp, line, bp.s_start, bp.e_target, s_pass, bp.e_target, rec, tau)
    if bp.stage == "forward":
        if bp.s_pass >= lp.distance_m - 1e-6 and not _rejoin_waypoint(
            lp, line, bp, tau, hits, watch, config, events
        ):
            return line
        bp.stage = "back"
        return segment(lp, line, bp.s_pass, bp.e_target, bp.s_pass, 0.0, rec, tau)
    return None


def _rejoin_waypoint(
    lp: LegPlan,
    line: Line,
    bp: Bypass,
    tau: float,
    hits: Hits | None,
    watch: ClearWatch,
    config: SimConfig,
    events: list[NavEvent],
) -> bool:
    """Beside the waypoint at the end of a bypass: whether the robot may step back onto
    it. It stays aside while anything unexpected stands within the clearance of the
    robot's footprint on the waypoint, or within the protection distance ahead of it
    (stepping back that close would stop it at once), and goes on once the way has been
    seen clear."""
    if hits is None:
        return False
    half_along, half_across = half_extents(config.robot, lp.heading_rad, line.theta0)
    blocked = lookout.waypoint_blocked(hits, lp, half_along, half_across, config.nav)
    if not bp.end_blocked and not blocked:
        return True
    if not bp.end_blocked:
        bp.end_blocked = True
        watch.since_s = None
        events.append(BypassHeld(tau, "back", 0.0))
        return False
    if watch.seen_clear(tau, 0.0 if blocked else None, config.nav.clear_s):
        bp.end_blocked = False
        events.append(BypassResumed(tau, "back"))
        return True
    return False


def _hold_for_blocker(
    hits: Hits,
    line: Line,
    bp: Bypass,
    tau: float,
    watch: ClearWatch,
    config: SimConfig,
    events: list[NavEvent],
) -> bool:
    """Someone stepped into the bypass line the robot is on: stop short of them, and go
    on along the same line once the lasers see it clear. True while held."""
    nav = config.nav
    s_now, v_now, _ = line.profile.at(tau)
    half_along, half_across = half_extents(config.robot, line.heading_rad, line.theta0)
    hit = lookout.line_ahead(hits, line, s_now, half_along, half_across, nav)
    if hit is not None and not bp.held:
        # stop now at the recommended deceleration, harder if that would come too close
        rec = config.rec
        soon = s_now + v_now * v_now / (2 * rec.d_mps2)
        s_stop = max(min(hit - nav.protection_m - half_along, soon), s_now)
        line.profile = profiles.stop_at(s_now, v_now, s_stop, rec, tau, nav.brake_mps2)
        bp.held = True
        events.append(BypassHeld(tau, bp.stage, hit - s_now))
    elif bp.held and watch.seen_clear(tau, hit, nav.clear_s) and tau >= line.profile.t_end:
        line.profile = profiles.min_time(s_now, 0.0, line.length, config.rec, tau)
        bp.held = False
        events.append(BypassResumed(tau, bp.stage))
    return bp.held
