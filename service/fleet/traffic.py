"""The shared world across workers: every robot's true state relayed to every worker, and
the traffic rules decided once for the whole fleet (`sim.traffic`, as offline), in a
process of their own (the decider): a decision, CPU-bound Python for up to seconds at a
thousand robots, never holds the API process's interpreter, its event loop, a request or
a stream. With a clock moved by hand (tests), in a thread of the API process instead."""

from __future__ import annotations

import contextlib
import logging
import math
import multiprocessing
import os
import time
from collections.abc import Callable
from concurrent.futures import Executor, Future, ProcessPoolExecutor, ThreadPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from multiprocessing.connection import Connection
from typing import TYPE_CHECKING, Literal

from service.clock import Clock
from service.fleet.publish import Publisher
from service.messages import ReservationOut, TrafficMsg, YieldOut
from service.workers.backend import WorkerBackend
from service.workers.loop import exit_when_orphaned
from service.workers.protocol import TrafficOrder
from sim.params import NavParams, RobotParams, SimConfig
from sim.shared import RobotState, SharedWorld, closest_robots
from sim.traffic import Agent, Deadlock, Traffic, TrafficParams, TrafficView

if TYPE_CHECKING:
    from sim.fabmap import FabMap

log = logging.getLogger(__name__)


# The states are relayed every tick (0.1 s of world time). The reservations are decided at
# every tick as the simulation offline decides them (at every laser scan) while a decision
# takes at most DECIDE_DUTY of the wall time since the last one began, and otherwise every
# DECIDE_EVERY-th tick (0.5 s), or as soon after as the last decision has been made: a
# large fleet's decisions never take the API's process for themselves; and never more
# than DECIDE_MAX_DUTY (a decision that took d seconds of wall time is followed by the next
# d / DECIDE_MAX_DUTY after it began, at the earliest), so that the decider, which runs at
# a lower priority than the workers (DECIDER_NICE), leaves the cores to the robots' control
# loops when a fleet's decisions take long (1000 robots: about 2 s of CPU each). A late
# decision only delays a grant: each robot's last order stays in force in its worker, and
# it never passes the point that order lets it reach. A clock moved by hand
# (`tick(wait=True)`) decides every DECIDE_EVERY-th tick, whatever the wall time, to stay
# reproducible.
DECIDE_EVERY = 5
DECIDE_DUTY = 0.2
DECIDE_MAX_DUTY = 0.5
DECIDER_NICE = 5  # added to the decider process's niceness: the workers' loops come first
DECIDER_START_S = 30.0  # [s] of wall time the service's start waits for the decider at most
GAP_CAP_M = 10.0  # [m] gaps between robots are measured up to this; farther counts as this

Decider = Literal["process", "thread"]

# The decider's own `Traffic` (the rules keep state from one decision to the next): one
# per process, made by `_start_decider` when the decider process starts.
_traffic: Traffic | None = None


def _start_decider(
    fab_map: FabMap, robot: RobotParams, nav: NavParams, lifeline: Connection
) -> None:
    global _traffic
    exit_when_orphaned(lifeline)  # the API killed: the decider ends with it
    with contextlib.suppress(OSError):  # (a platform without niceness: the same priority)
        os.nice(DECIDER_NICE)
    _traffic = Traffic(fab_map, robot, nav)


def _ready() -> bool:
    """Nothing but to have the decider started (`_start_decider`) before a decision is due."""
    return _traffic is not None


def _decide(agents: list[Agent], t: float) -> tuple[TrafficView, float]:
    """One decision of the rules in the decider process; the view and its wall time [s]."""
    assert _traffic is not None, "the decider was not started"
    return _decide_with(_traffic, agents, t)


def _decide_with(traffic: Traffic, agents: list[Agent], t: float) -> tuple[TrafficView, float]:
    began = time.perf_counter()
    view = traffic.update(agents, t)
    return view, time.perf_counter() - began


class FleetTraffic:
    """Collects the robots' states from the workers; each fleet tick, decides right of way
    and sends every worker the others' states and its robots' orders.

    What a robot's lasers see of a robot on another worker is at most one tick (0.1 s of
    world time, and at least 10 ms of wall time) plus the pipe's latency old; of one on its
    own worker, at most one laser period (0.1 s of world time).

    The decision runs in one thread (`Traffic` is only ever touched there) on a snapshot
    of the states taken at its tick; the view it makes is taken up at the first tick after
    it is done, and the orders relayed meanwhile are the last view's."""

    def __init__(
        self,
        clock: Clock,
        backend: WorkerBackend,
        publish: Publisher,
        fab_map: FabMap,
        decider: Decider = "process",
    ) -> None:
        c = SimConfig()
        self.clock = clock
        self.backend = backend
        self.publish = publish
        self.world = SharedWorld(c.robot, c.sensors.laser_range_m + 2.0)
        self._decider = decider
        self._decider_args = (fab_map, c.robot, c.nav)
        self._lifeline: tuple[Connection, Connection] | None = None
        # the thread decider's rules, in this process (the process decider keeps its own)
        self._local = Traffic(fab_map, c.robot, c.nav) if decider == "thread" else None
        self.deadlocks: list[Deadlock] = []  # rings of waits found, every decision's
        self.view = TrafficView()
        self._shown: tuple[YieldOut, ...] = ()
        self._held: tuple[ReservationOut, ...] = ()
        self._since = DECIDE_EVERY  # ticks since the last decision began
        self._began_wall = -math.inf  # [s] perf_counter when the last decision began
        self._warming: Future[bool] | None = None
        self._pool = self._new_pool()
        self._wait_for_decider()
        self._pending: Future[tuple[TrafficView, float]] | None = None
        self._seen: dict[str, float] = {}  # per robot: the time of the state decided on
        self._seeing: dict[str, float] = {}  # the same, for the decision in progress
        self.decided_s: float | None = None  # [s] wall time the last decision took
        self.gap_m = GAP_CAP_M  # [m] the least gap between two robots' chassis now
        self.least_gap_m = GAP_CAP_M  # [m] and since the service started
        self.field_m = TrafficParams().field_m
        self._inside: tuple[str, str] | None = None  # the closest pair, while inside it
        # Called from the decision's thread when a decision started by `tick` is done: the
        # service's loop then takes it up with `adopt_now` (None: at the next tick).
        self.on_decided: Callable[[], None] | None = None
        self._closed = False

    def _wait_for_decider(self) -> None:
        """At the service's start, until the decider process has started (at most
        DECIDER_START_S): the service takes missions once their first decision can come
        at the next ticks."""
        warming = self._warming
        if warming is None:
            return
        try:
            warming.result(timeout=DECIDER_START_S)
        except Exception:
            log.warning(
                "The traffic decider did not start within %.0f s; the first decisions wait for it.",
                DECIDER_START_S,
            )

    def on_state(self, state: RobotState) -> None:
        self.world.update(state)

    def remove(self, robot_id: str) -> None:
        self.world.remove(robot_id)

    def tick(self, wait: bool = False) -> bool:
        """Take up a decision made, start the next one when due, relay, and tell the
        streams when who waits for whom has changed. True when a new view was taken up.
        `wait`: the decision started is waited for and relayed at once (a clock the caller
        moves by hand)."""
        if self._closed:
            return False  # (a tick between the service's shutdown and its ticker's end)
        adopted = self._adopt()
        if not self.world.states:
            return adopted
        t = self.clock.now()
        self._since += 1
        self._measure_gap(t)
        if self._pending is None and self._due(wait):
            self._since = 0
            self._began_wall = time.perf_counter()
            self._seeing = {rid: s.t_s for rid, s in self.world.states.items()}
            agents = self.world.agents()
            try:
                self._pending = self._submit(agents, t)
            except BrokenProcessPool:
                self._restart_decider()
                self._pending = self._submit(agents, t)
            if wait:
                adopted = self.settle() or adopted
            elif self.on_decided is not None:
                tell = self.on_decided
                self._pending.add_done_callback(lambda _done: tell())
        self._relay()
        return adopted

    def adopt_now(self) -> bool:
        """Take up the decision in progress if it is done, and relay its orders at once
        rather than at the next tick; True when a new view was taken up."""
        if self._closed or not self._adopt():
            return False
        if self.world.states:
            self._relay()
        return True

    def _relay(self) -> None:
        """Send every worker the others' states and its robots' orders of the view in
        force; tell the streams when who waits for whom has changed."""
        orders = {
            rid: TrafficOrder(
                rid,
                self.view.yields.get(rid),
                tuple(sorted(self.view.standing.get(rid, ()))),
                self._seen.get(rid, -math.inf),
            )
            for rid in self.world.states
        }
        # the workers need the others' footprints only: routes and predictions stay here
        light = tuple(
            RobotState(s.id, s.x, s.y, s.theta, s.speed_mps, s.t_s)
            for s in self.world.states.values()
        )
        self.backend.share_world(light, orders)
        shown = self.yields_out()
        held = self.reservations_out()
        if shown != self._shown or held != self._held:
            self._shown, self._held = shown, held
            self.publish.telemetry(TrafficMsg(yields=list(shown), reservations=list(held)))

    def _due(self, wait: bool) -> bool:
        """A decision is due at this tick (none is in progress)."""
        if wait or self.decided_s is None:
            return self._since >= DECIDE_EVERY
        since = time.perf_counter() - self._began_wall
        duty = DECIDE_MAX_DUTY if self._since >= DECIDE_EVERY else DECIDE_DUTY
        return since >= self.decided_s / duty

    def _submit(self, agents: list[Agent], t: float) -> Future[tuple[TrafficView, float]]:
        if self._local is not None:
            return self._pool.submit(_decide_with, self._local, agents, t)
        return self._pool.submit(_decide, agents, t)

    def _new_pool(self) -> Executor:
        """The decider: a process of its own (spawned: the API process has threads), its
        `Traffic` made at its start, or a thread of this process."""
        if self._decider == "thread":
            return ThreadPoolExecutor(1, thread_name_prefix="ontime-traffic")
        ctx = multiprocessing.get_context("spawn")
        # Its only write end stays here: the decider reads EOF once this process is gone,
        # however it ended.
        self._close_lifeline()
        self._lifeline = ctx.Pipe(duplex=False)
        pool = ProcessPoolExecutor(
            1,
            mp_context=ctx,
            initializer=_start_decider,
            initargs=(*self._decider_args, self._lifeline[0]),
        )
        # started now, not at the first decision: a robot given a mission waits for that
        # decision (no grant, no entry), and a process spawned then, its imports and its
        # rules made, took 2 s of wall time under load (20 s of world time at --speed 10)
        self._warming = pool.submit(_ready)
        return pool

    def _close_lifeline(self) -> None:
        for conn in self._lifeline or ():
            with contextlib.suppress(OSError):
                conn.close()
        self._lifeline = None

    def _restart_decider(self) -> None:
        """A decider that died is started again (its rules' memory of the last decisions
        is lost; the robots' orders stay in force until the next decision)."""
        log.error("The traffic decider stopped; starting it again.")
        with contextlib.suppress(Exception):
            self._pool.shutdown(wait=False, cancel_futures=True)
        self._pool = self._new_pool()

    def _adopt(self) -> bool:
        """Take up the decision in progress if it is done (a failed one is logged and the
        last view stays in force)."""
        pending = self._pending
        if pending is None or not pending.done():
            return False
        self._pending = None
        try:
            self.view, self.decided_s = pending.result()
            self._seen = self._seeing
            self.deadlocks.extend(self.view.deadlocks)
        except BrokenProcessPool:
            self._restart_decider()
            return False
        except Exception:
            log.exception("The traffic decision failed; the last orders stay in force.")
            return False
        return True

    def settle(self, timeout_s: float = 60.0) -> bool:
        """Wait for the decision in progress and take it up; True when a new view was."""
        pending = self._pending
        if pending is not None:
            with contextlib.suppress(Exception):  # `_adopt` logs it
                pending.result(timeout_s)
        return self._adopt()

    def close(self) -> None:
        """Stop the decider; a tick after this does nothing."""
        self._closed = True
        self._pool.shutdown(wait=True, cancel_futures=True)
        self._close_lifeline()

    def _measure_gap(self, t: float) -> None:
        """The least gap between two chassis now and since start; a warning each time two
        robots come inside the protective field (once per pair until they are out of it)."""
        self.gap_m, pair = closest_robots(self.world.footprints(), GAP_CAP_M)
        self.least_gap_m = min(self.least_gap_m, self.gap_m)
        inside = pair if pair is not None and self.gap_m < self.field_m else None
        if inside is not None and inside != self._inside:
            a = self.world.states[inside[0]]
            log.warning(
                "Robots %s and %s are %.3f m apart at (%.2f, %.2f), world time %.1f s: "
                "inside the protective field of %.2f m.",
                *inside,
                self.gap_m,
                a.x,
                a.y,
                t,
                self.field_m,
            )
        self._inside = inside

    def reservations_out(self) -> tuple[ReservationOut, ...]:
        """Who holds which stretch ahead, as the streams show it (sorted by robot)."""
        return tuple(
            ReservationOut(robot_id=rid, path=list(path))
            for rid, path in sorted(self.view.reserved.items())
        )

    def yields_out(self) -> tuple[YieldOut, ...]:
        """Who waits for whom, as the streams show it (sorted by robot): the orders that
        hold a robot for another (not a robot's movement authority alone)."""
        out = []
        waits = self.view.waits()
        for rid in sorted(waits):
            y = waits[rid]
            release = y.release_s if math.isfinite(y.release_s) else None
            out.append(
                YieldOut(
                    robot_id=rid,
                    for_robot=y.for_robot,
                    kind=y.kind,
                    reason=y.reason,
                    hold=(round(y.hold.x, 3), round(y.hold.y, 3)),
                    zone=(
                        (round(y.zone[0][0], 3), round(y.zone[0][1], 3)),
                        (round(y.zone[1][0], 3), round(y.zone[1][1], 3)),
                    ),
                    release_at=None if release is None else self.clock.iso(release),
                )
            )
        return tuple(out)
