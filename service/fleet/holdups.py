"""What holds the running robots: the traffic rules' decisions taken up (each wait booked
to the waiting robot's mission as the cause at work) and robot_stuck, told what holds the
robot that stands still (the yield in force, its mission's encounter, the obstacles)."""

from __future__ import annotations

import asyncio
import contextlib
import logging

from service.clock import Clock
from service.fleet.causes import robot_cause
from service.fleet.obstacles import Obstacles
from service.fleet.onmap import nearest_fixture
from service.fleet.robots import Robots
from service.fleet.stuck import Around, StuckWatch
from service.fleet.traffic import FleetTraffic
from service.messages import AlertMsg
from service.metrics import Metrics
from service.workers.protocol import RobotStateRec
from sim.shared import point_segment_distance

log = logging.getLogger(__name__)

# [m] an obstacle whose footprint comes this close to the stretch a robot is held short of
# is in its way (the stretch is its route's centre line; an aisle is about 2 m wide)
IN_WAY_M = 1.0


class Holdups:
    """The traffic's ticks and decisions on the fleet's side, and the stuck watch."""

    def __init__(
        self,
        clock: Clock,
        robots: Robots,
        obstacles: Obstacles,
        traffic: FleetTraffic,
        stuck: StuckWatch,
        metrics: Metrics,
    ) -> None:
        self.clock = clock
        self.robots = robots
        self.obstacles = obstacles
        self.traffic = traffic
        self.stuck = stuck
        self.metrics = metrics

    def saw(self, rec: RobotStateRec) -> None:
        """A robot's true state from its worker: to the traffic's shared world and the
        stuck watch."""
        r = self.robots.by_id.get(rec.robot_id)
        if r is None:
            return
        self.traffic.on_state(rec.state)
        m = self.robots.running(r)
        st = rec.state
        self.stuck.saw(r.id, m.id if m else None, st.x, st.y, st.waiting_for, self.clock.now())

    def forget(self, robot_id: str) -> None:
        """A robot removed: out of the traffic and the stuck watch."""
        self.traffic.remove(robot_id)
        self.stuck.forget(robot_id)

    def tick(self, settle: bool = False) -> None:
        """The traffic rules' tick (`FleetTraffic.tick`); a decision taken up is timed.
        `settle`: wait for the decision the tick starts (a clock moved by hand)."""
        if self.traffic.tick(wait=settle):
            self._took_up()

    def decided(self) -> None:
        """A decision is done between two ticks: its orders go out now."""
        if self.traffic.adopt_now():
            self._took_up()

    def _took_up(self) -> None:
        if self.traffic.decided_s is not None:
            self.metrics.traffic_decision.observe(self.traffic.decided_s)
        self._expect_waits()

    def _expect_waits(self) -> None:
        """Each running mission's lateness is booked to the robot it was just told to wait
        for, from the decision on (its margin shows the wait before the robot brakes)."""
        waits = self.traffic.view.waits()
        fab_map = self.obstacles.fab_map
        for r in self.robots.by_id.values():
            m = self.robots.running(r)
            if m is None:
                continue
            y = waits.get(r.id)
            if y is None or not y.for_robot:
                m.causes.expect(None)
            else:
                zone = nearest_fixture(fab_map, y.hold.x, y.hold.y)
                m.causes.expect(robot_cause(y.for_robot), zone)

    def stuck_alerts(self) -> list[AlertMsg]:
        """robot_stuck for the running robots that have stood still too long, each told
        what holds it: the yield in force, its mission's encounter, the obstacles."""
        now = self.clock.now()
        now_iso = self.clock.iso(now)
        out = []
        in_way = self._in_way()
        for r in self.robots.by_id.values():
            m = self.robots.running(r)
            if m is None:
                continue
            held = self.traffic.view.yields.get(r.id)
            around = Around(
                mode=r.tel.mode if r.tel is not None else None,
                t_s=None if m.started_world is None else now - m.started_world,
                time=now_iso,
                margin_s=m.record.margin_s,
                yields_to=held.for_robot if held is not None else None,
                cause=m.causes.current,
                on_map=self.obstacles.live,
                in_way=in_way.get(r.id),
            )
            alert = self.stuck.check(r.id, m.id, now, around)
            if alert is not None:
                out.append(alert)
        return out

    def _in_way(self) -> dict[str, str]:
        """For each running robot held by an obstacle on the map, that obstacle: the one it
        deals with, one it can see in the stretch the traffic rules hold it short of, or
        one that holds the robot it waits for (down a queue of any length)."""
        live = self.obstacles.live
        waits = self.traffic.view.waits()
        states = self.traffic.world.states
        direct: dict[str, str] = {}
        waits_for: dict[str, str] = {}
        for r in self.robots.by_id.values():
            m = self.robots.running(r)
            if m is None:
                continue
            kind, _, what = m.causes.current.partition(":")
            y = waits.get(r.id)
            st = states.get(r.id)
            if kind == "obstacle" and what in live:
                direct[r.id] = what
            elif y is not None:
                (x0, y0), (x1, y1) = y.zone
                for o in live.values():
                    reach = IN_WAY_M + max(o.rect.length_m, o.rect.width_m) / 2
                    if (
                        o.seen_by(m.id)
                        and point_segment_distance(o.rect.cx, o.rect.cy, x0, y0, x1, y1) < reach
                    ):
                        direct[r.id] = o.id
                        break
            other = (y.for_robot if y is not None else None) or (st.waiting_for if st else None)
            if other:
                waits_for[r.id] = other
        out = dict(direct)
        for rid in waits_for:
            seen = {rid}
            at = waits_for[rid]
            while at not in out and at in waits_for and at not in seen:
                seen.add(at)
                at = waits_for[at]
            if at in out and rid not in out:
                out[rid] = out[at]
        return out


async def traffic_ticks(holdups: Holdups, period_s: float) -> None:
    """The traffic decisions and the shared world's relay, every `period_s` of wall time;
    a decision done between two ticks is taken up and its orders relayed as soon as it is
    (a grant reaches its robot a tick earlier)."""
    loop = asyncio.get_running_loop()
    decided = asyncio.Event()

    def tell() -> None:  # from the decision's thread
        with contextlib.suppress(RuntimeError):  # the loop has closed: the service stopped
            loop.call_soon_threadsafe(decided.set)

    holdups.traffic.on_decided = tell
    try:
        while True:
            until = loop.time() + period_s
            while (left := until - loop.time()) > 0:
                try:
                    await asyncio.wait_for(decided.wait(), left)
                except TimeoutError:
                    break
                decided.clear()
                try:
                    holdups.decided()
                except Exception:
                    log.exception("Taking up the traffic decision failed.")
            try:
                holdups.tick()
            except Exception:
                log.exception("The traffic decision failed.")
    finally:
        holdups.traffic.on_decided = None
