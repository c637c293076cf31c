"""The dashboard's share of one core while it renders a fleet, and the synthetic fleet it uses.

`bench_dashboard()` runs a real `Dashboard` (a viser server on a free port) fed by
`SyntheticFleet`, which emits the messages of docs/streams.md at the service's rate: a pose
per robot per tick, profiles at mission start and after re-plans, obstacles coming and going,
events and alerts. It reports process CPU time over wall time while it runs.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any, Literal

from service.messages import (
    AlertMsg,
    EventMsg,
    ObstacleMsg,
    PoseMsg,
    ProfileMsg,
    SnapshotMsg,
    StreamMessage,
    Velocity,
)
from service.schemas import MissionPublic, Mode, ObstaclePublic, RobotPublic
from service.schemas.common import Pose
from service.schemas.common import Velocity as VelocityPublic
from web.mapview import Fixture

CELL_X_M = 9.0  # [m] each robot loops in its own bay of the floor
CELL_Y_M = 7.0
LOOP_X_M = 6.0
LOOP_Y_M = 4.0
V_MPS = 1.0  # [m/s] cruise speed of the planned profile
LEG_S = 8.0  # [s] planned duration of each leg


@dataclass(frozen=True, slots=True)
class SynthMap:
    """A floor with the attributes of `sim.fabmap.FabMap`: bays in a grid, tools between them."""

    name: str
    bounds: tuple[float, float, float, float]
    fixtures: tuple[Fixture, ...]

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "bounds": list(self.bounds),
            "fixtures": [
                {
                    "cx": f.cx,
                    "cy": f.cy,
                    "length_m": f.length_m,
                    "width_m": f.width_m,
                    "yaw": f.yaw,
                    "kind": f.kind,
                    "name": f.name,
                }
                for f in self.fixtures
            ],
        }


def synthetic_map(n_robots: int) -> SynthMap:
    cols = max(1, math.ceil(math.sqrt(n_robots)))
    rows = max(1, math.ceil(n_robots / cols))
    w, h = cols * CELL_X_M, rows * CELL_Y_M
    fixtures: list[Fixture] = []
    for i in range(cols):
        for j in range(rows):
            cx, cy = (i + 0.5) * CELL_X_M, (j + 0.5) * CELL_Y_M
            fixtures.append(Fixture(cx, cy, LOOP_X_M - 2.0, LOOP_Y_M - 2.0, name=f"tool-{i}-{j}"))
    t = 0.2
    fixtures += [
        Fixture(w / 2, -t / 2, w, t, kind="wall", name="south"),
        Fixture(w / 2, h + t / 2, w, t, kind="wall", name="north"),
        Fixture(-t / 2, h / 2, t, h, kind="wall", name="west"),
        Fixture(w + t / 2, h / 2, t, h, kind="wall", name="east"),
    ]
    return SynthMap("synthetic", (0.0, 0.0, w, h), tuple(fixtures))


def mission_public(**fields: Any) -> MissionPublic:
    """A mission as the stream carries it, from `fields` (id, robot_id, status, start,
    waypoints at least); what they leave out is what a mission without predictions has."""
    blank: dict[str, Any] = {
        "policy": "asap", "disturbances": [], "legs": [], "due_at": None,
        "deadline_s": sum(float(w["duration_s"]) for w in fields.get("waypoints", ())),
        "deadline_at": None, "predicted_start_at": None, "predicted_end_at": None,
        "margin_start_s": 0.0, "margin_s": None, "predicted_lateness_s": None,
        "lateness_s": None, "causes": [], "created_at": "2025-01-01T00:00:00+00:00",
        "start_at": None, "started_at": None, "ended_at": None, "reason": None,
    }  # fmt: skip
    return MissionPublic.model_validate(blank | fields)


def robot_public(
    robot_id: str, mission_id: str | None, x: float, y: float, **fields: Any
) -> RobotPublic:
    """A robot as a snapshot carries it, standing at (x, y) [m] unless `fields` say more."""
    blank: dict[str, Any] = {
        "id": robot_id, "pose": Pose(x=x, y=y, theta=0.0),
        "velocity": VelocityPublic(vx=0.0, vy=0.0, omega=0.0), "speed_mps": 0.0,
        "mode": "idle", "mission_id": mission_id, "worker": 0,
    }  # fmt: skip
    return RobotPublic.model_validate(blank | fields)


def _trapezoid(duration_s: float, length_m: float, n: int = 21) -> tuple[list[float], list[float]]:
    """A rest-to-rest trapezoidal speed profile covering `length_m` in `duration_s`."""
    ramp = duration_s / 4
    v = length_m / (duration_s - ramp)
    ts = [duration_s * k / (n - 1) for k in range(n)]
    vs = [v * min(1.0, t / ramp, (duration_s - t) / ramp) for t in ts]
    return ts, vs


@dataclass(slots=True)
class _Robot:
    robot_id: str
    mission_id: str
    corners: list[tuple[float, float]]
    blocked: bool  # meets an obstacle on its second leg
    t_s: float = 0.0
    late: bool = False
    obstacle_id: str | None = None
    events: list[str] = field(default_factory=list)


class SyntheticFleet:
    """Robots looping round their bays, as stream messages. `tick(dt_s)` yields one tick's."""

    def __init__(self, n_robots: int, blocked_every: int = 4) -> None:
        self.map = synthetic_map(n_robots)
        cols = max(1, math.ceil(math.sqrt(n_robots)))
        self.robots: list[_Robot] = []
        for k in range(n_robots):
            i, j = k % cols, k // cols
            x0, y0 = (
                i * CELL_X_M + (CELL_X_M - LOOP_X_M) / 2,
                j * CELL_Y_M + (CELL_Y_M - LOOP_Y_M) / 2,
            )
            corners = [(x0, y0), (x0 + LOOP_X_M, y0), (x0 + LOOP_X_M, y0 + LOOP_Y_M),
                       (x0, y0 + LOOP_Y_M), (x0, y0)]  # fmt: skip
            self.robots.append(
                _Robot(f"r{k + 1}", f"m{k + 1}", corners, blocked=k % blocked_every == 1)
            )
        self.obstacles: dict[str, ObstaclePublic] = {}

    def mission(self, r: _Robot) -> MissionPublic:
        x0, y0 = r.corners[0]
        waypoints = []
        for (ax, ay), (bx, by) in zip(r.corners, r.corners[1:], strict=False):
            waypoints.append(
                {"x": bx, "y": by, "theta": math.atan2(by - ay, bx - ax), "duration_s": LEG_S}
            )
        return mission_public(
            id=r.mission_id, robot_id=r.robot_id, status="running",
            start={"x": x0, "y": y0, "theta": 0.0}, waypoints=waypoints,
            margin_s=6.0, lateness_s=0.0,
        )  # fmt: skip

    def snapshot(self) -> SnapshotMsg:
        return SnapshotMsg(
            robots=[robot_public(r.robot_id, r.mission_id, *r.corners[0]) for r in self.robots],
            missions=[self.mission(r) for r in self.robots],
            queued_total=0,
            obstacles=list(self.obstacles.values()),
            map=self.map.to_dict(),
        )

    def start(self) -> Iterator[StreamMessage]:
        """The messages at mission start: the snapshot, then each mission's planned profile."""
        yield self.snapshot()
        for r in self.robots:
            yield self._planned(r)

    def _planned(self, r: _Robot) -> ProfileMsg:
        ts: list[float] = []
        vs: list[float] = []
        for leg, ((ax, ay), (bx, by)) in enumerate(zip(r.corners, r.corners[1:], strict=False)):
            t, v = _trapezoid(LEG_S, math.hypot(bx - ax, by - ay))
            ts += [leg * LEG_S + x for x in t]
            vs += v
        return ProfileMsg(robot_id=r.robot_id, mission_id=r.mission_id, reason="planned",
                          t_s=ts, v_mps=vs)  # fmt: skip

    def _where(self, r: _Robot, t: float) -> tuple[float, float, float, float, int]:
        """Position, heading, speed and leg (1-based) at mission time `t` on the plan."""
        legs = len(r.corners) - 1
        t = t % (LEG_S * legs)
        leg = min(int(t // LEG_S), legs - 1)
        (ax, ay), (bx, by) = r.corners[leg], r.corners[leg + 1]
        length = math.hypot(bx - ax, by - ay)
        ts, vs = _trapezoid(LEG_S, length, 81)
        tau = t - leg * LEG_S
        s = 0.0
        speed = 0.0
        for k in range(1, len(ts)):
            if ts[k] > tau:
                frac = (tau - ts[k - 1]) / (ts[k] - ts[k - 1])
                speed = vs[k - 1] + frac * (vs[k] - vs[k - 1])
                s += 0.5 * (vs[k - 1] + speed) * (tau - ts[k - 1])
                break
            s += 0.5 * (vs[k - 1] + vs[k]) * (ts[k] - ts[k - 1])
        f = min(1.0, s / length)
        return ax + f * (bx - ax), ay + f * (by - ay), math.atan2(by - ay, bx - ax), speed, leg + 1

    def tick(self, dt_s: float) -> Iterator[StreamMessage]:
        """Advance every robot by `dt_s` of mission time; yield the messages that makes."""
        now = datetime.now(UTC).isoformat()
        for r in self.robots:
            r.t_s += dt_s
            mode: Mode = "following"
            t_plan = r.t_s
            # A blocked robot waits 6 s for an obstacle on its second leg, then catches up.
            if r.blocked and 11.0 <= r.t_s % 32.0 < 17.0:
                mode, t_plan = "waiting", 11.0 + (r.t_s // 32.0) * 32.0
                if r.obstacle_id is None:
                    yield from self._block(r, now)
            elif r.blocked and 17.0 <= r.t_s % 32.0 < 24.0:
                mode = "recovering"
                if r.obstacle_id is not None:
                    yield from self._unblock(r, now)
            x, y, theta, speed, leg = self._where(r, t_plan)
            if mode == "waiting":
                speed = 0.0
            # Waiting eats the margin (6 s down to -3 s); catching up wins it back.
            phase = r.t_s % 32.0
            margin = 6.0
            if mode == "waiting":
                margin = 6.0 - 1.5 * (phase - 11.0)
            elif mode == "recovering":
                margin = -3.0 + 9.0 * (phase - 17.0) / 7.0
            yield PoseMsg(
                robot_id=r.robot_id, mission_id=r.mission_id, t_s=r.t_s, time=now,
                x=x, y=y, theta=theta,
                velocity=Velocity(speed * math.cos(theta), speed * math.sin(theta), 0.0),
                speed_mps=speed, v_ref_mps=speed, mode=mode, leg=leg,
                margin_s=margin, lateness_s=max(0.0, -margin),
            )  # fmt: skip
            if margin < 0 and not r.late:
                r.late = True
                yield self._alert(r, "margin_negative", margin, now)
            elif margin >= 0 and r.late:
                r.late = False
                yield self._alert(r, "margin_recovered", margin, now)

    def _block(self, r: _Robot, now: str) -> Iterator[StreamMessage]:
        x, y, theta, _, _ = self._where(r, r.t_s + 1.5)
        r.obstacle_id = f"ob-{r.robot_id}"
        obstacle = ObstaclePublic(
            id=r.obstacle_id, x=x, y=y, yaw=theta, width_m=0.8, depth_m=0.5, lifetime_s=6.0,
            appeared_at=now, robot_id=r.robot_id,
        )  # fmt: skip
        self.obstacles[r.obstacle_id] = obstacle
        yield ObstacleMsg(event="added", obstacle=obstacle)
        yield EventMsg(robot_id=r.robot_id, mission_id=r.mission_id, t_s=r.t_s, time=now,
                       kind="obstacle_detected", data={"action": "wait"})  # fmt: skip

    def _unblock(self, r: _Robot, now: str) -> Iterator[StreamMessage]:
        assert r.obstacle_id is not None
        obstacle = self.obstacles.pop(r.obstacle_id)
        r.obstacle_id = None
        yield ObstacleMsg(event="removed", obstacle=obstacle)
        t0 = r.t_s
        ts = [t0 + k * 0.5 for k in range(15)]
        vs = [min(1.6, 0.8 * (k * 0.5)) * min(1.0, (7.0 - k * 0.5) / 1.5) for k in range(15)]
        yield ProfileMsg(robot_id=r.robot_id, mission_id=r.mission_id, reason="reconfigured",
                         t_s=ts, v_mps=vs)  # fmt: skip
        yield EventMsg(robot_id=r.robot_id, mission_id=r.mission_id, t_s=t0, time=now,
                       kind="replanned", data={})  # fmt: skip

    def _alert(
        self,
        r: _Robot,
        kind: Literal["margin_negative", "margin_recovered"],
        margin: float,
        now: str,
    ) -> AlertMsg:
        text = (
            f"{r.robot_id} will be late by {-margin:.1f} s"
            if kind == "margin_negative"
            else f"{r.robot_id} is back within its margin ({margin:.1f} s)"
        )
        return AlertMsg(type=kind, robot_id=r.robot_id, mission_id=r.mission_id, t_s=r.t_s,
                        time=now, margin_s=margin, predicted_lateness_s=max(0.0, -margin),
                        message=text)  # fmt: skip


def bench_feed(n_robots: int = 100, ticks: int = 100, rounds: int = 3) -> dict[str, Any]:
    """The service's in-process feed of the dashboard, per message [us]: `feed_us` the
    hub's message subscriptions into the reducer (Hub.publish, the drain, FleetState.apply),
    as the lifespan wires them; `text_roundtrip_us` the JSON text and its parse that the feed
    spent on each message when it subscribed like a WebSocket client (messages.encode, then
    json.loads), kept as the reference. The best of `rounds`, over `ticks` of the fleet."""
    from service.hub import Hub
    from service.messages import encode
    from web.state import FleetState

    fleet = SyntheticFleet(n_robots)
    start = list(fleet.start())
    batches = [list(fleet.tick(0.1)) for _ in range(ticks)]
    messages = sum(len(b) for b in batches)
    feed_s = text_s = math.inf
    for _ in range(rounds):
        hub = Hub()
        subs = [hub.subscribe_messages("telemetry"), hub.subscribe_messages("alerts")]
        state = FleetState()
        for msg in start:
            state.apply(msg)
        t0 = time.perf_counter()
        for batch in batches:
            for msg in batch:
                hub.publish("alerts" if isinstance(msg, AlertMsg) else "telemetry", msg)
            for sub in subs:
                for msg in sub.drain():
                    state.apply(msg)
        feed_s = min(feed_s, time.perf_counter() - t0)
        t0 = time.perf_counter()
        for batch in batches:
            for msg in batch:
                json.loads(encode(msg))
        text_s = min(text_s, time.perf_counter() - t0)
    return {
        "feed_messages": messages,
        "feed_us": 1e6 * feed_s / messages,
        "text_roundtrip_us": 1e6 * text_s / messages,
    }


def bench_dashboard(n_robots: int = 100, hz: float = 10.0, seconds: float = 10.0) -> dict[str, Any]:
    """Run the dashboard for `seconds` with `n_robots` posing at `hz`; its share of one core.

    Returns `cpu_share` (process CPU time over wall time, less the time spent building the
    messages; publishing them counts), `render_cpu_share` (the render thread alone),
    `publish_us` (mean time of one `publish`), the counts behind them, and `bench_feed`'s.
    """
    from web.dashboard import Dashboard

    fleet = SyntheticFleet(n_robots)
    dash = Dashboard(fleet.map, host="127.0.0.1", port=0, render_hz=hz)
    for msg in fleet.start():
        dash.publish(msg)
    dash.start()
    try:
        period = 1.0 / hz
        messages = 0
        publish_s = 0.0
        render_cpu0, passes0 = dash.render_cpu_s, dash.render_passes
        cpu0, wall0 = time.process_time(), time.monotonic()
        next_tick = wall0
        feed_cpu = 0.0  # [s] building the messages: the service's work, not the dashboard's
        while time.monotonic() - wall0 < seconds:
            f0 = time.thread_time()
            batch = list(fleet.tick(period))
            feed_cpu += time.thread_time() - f0
            p0 = time.perf_counter()
            for msg in batch:
                dash.publish(msg)
            publish_s += time.perf_counter() - p0
            messages += len(batch)
            next_tick += period
            time.sleep(max(0.0, next_tick - time.monotonic()))
        wall = time.monotonic() - wall0
        cpu = time.process_time() - cpu0 - feed_cpu
        render_cpu = dash.render_cpu_s - render_cpu0
        passes = dash.render_passes - passes0
    finally:
        dash.stop()
    return {
        "n_robots": n_robots,
        "hz": hz,
        "seconds": round(wall, 2),
        "messages": messages,
        "render_passes": passes,
        "cpu_share": cpu / wall,
        "render_cpu_share": render_cpu / wall,
        "publish_us": 1e6 * publish_s / max(1, messages),
        "target_cpu_share": 0.10,
        **bench_feed(n_robots),
    }
