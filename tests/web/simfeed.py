"""Stream messages from the real simulation, for driving the dashboard in tests.

A few `sim.robot.RobotSim` robots share one world of obstacles on a `sim.fabmap.FabMap`; the
test advances their sim clock directly and gets the messages of docs/streams.md that the
service would publish: poses at 10 Hz of sim time, profiles, missions, obstacles, events,
and margin alerts. It also implements the dashboard's operator actions on that world.
`obstacle_history` renders a `sim.obstacle_model.ObstacleModel` as GET /history/obstacles.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from cli.benchmarks.dashboard import mission_public
from service.messages import (
    AlertMsg,
    EventMsg,
    MissionMsg,
    ObstacleMsg,
    PoseMsg,
    ProfileMsg,
    SnapshotMsg,
    StreamMessage,
    Velocity,
)
from service.schemas import MissionPublic, ObstaclePublic, RobotPublic
from sim.events import wire
from sim.fabmap import FabMap
from sim.obstacle_model import ENOUGH_WEIGHT, ObstacleModel, Sighting, ZoneModel
from sim.robot import RobotSim
from sim.types import MissionSpec, Obstacle, Pose, Rect
from sim.zones import ZoneGrid

POSE_HZ = 10.0  # [Hz] of sim time
TIME = "2025-01-01T00:00:00+00:00"


@dataclass
class _Entry:
    robot_id: str
    sim: RobotSim
    spec: MissionSpec | None
    starts_at_s: float
    mission_id: str | None = None
    late: bool = False


@dataclass
class SimFeed:
    """Robots of the real simulation on one map. `advance(seconds)` returns the messages."""

    fab_map: FabMap
    entries: list[_Entry] = field(default_factory=list)
    world: list[Obstacle] = field(default_factory=list)
    t_s: float = 0.0  # [s] world sim time
    actions: list[tuple[Any, ...]] = field(default_factory=list)
    _pending: list[tuple[Any, ...]] = field(default_factory=list)
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _k: int = 0
    _dropped: int = 0

    def add_robot(
        self, robot_id: str, pose: Pose, spec: MissionSpec | None = None, starts_at_s: float = 0.0
    ) -> None:
        sim = RobotSim(spec.start if spec else pose, self.fab_map, seed=len(self.entries) + 1)
        self.entries.append(_Entry(robot_id, sim, spec, starts_at_s))

    # -- operator actions (called from the dashboard's threads; applied at the next step) --

    def identify(self, handshake: Mapping[str, str]) -> object:
        return "operator"  # this feed lets every browser act

    def remove_obstacle(self, operator: object, obstacle_id: str) -> None:
        with self._lock:
            self.actions.append(("remove_obstacle", obstacle_id))
            self._pending.append(("remove_obstacle", obstacle_id))

    def drop_obstacle(self, operator: object, robot_id: str, ahead_m: float) -> None:
        with self._lock:
            self.actions.append(("drop_obstacle", robot_id, ahead_m))
            self._pending.append(("drop_obstacle", robot_id, ahead_m))

    # -- messages ------------------------------------------------------------------------

    def snapshot(self) -> SnapshotMsg:
        return SnapshotMsg(
            robots=[self._robot(e) for e in self.entries],
            missions=[self._mission(e, "running") for e in self.entries if e.mission_id],
            queued_total=0,
            obstacles=[_obstacle_public(o) for o in self.world],
            map=self.fab_map.to_dict(),
        )

    def advance(self, seconds: float) -> list[StreamMessage]:
        """Step every robot by `seconds` of sim time; the messages that produced, in order."""
        out: list[StreamMessage] = []
        dt = self.entries[0].sim.config.dt_s
        pose_every = max(1, round(1.0 / (POSE_HZ * dt)))
        for _ in range(round(seconds / dt)):
            self._apply_actions(out)
            for o in [o for o in self.world if not o.alive(self.t_s)]:
                self.world.remove(o)
                out.append(ObstacleMsg(event="removed", obstacle=_obstacle_public(o)))
            for e in self.entries:
                if e.spec is not None and e.mission_id is None and self.t_s >= e.starts_at_s:
                    out.extend(self._start(e))
                step = e.sim.step(self.world, self.t_s)
                for o in step.spawned:
                    self.world.append(o)
                    out.append(ObstacleMsg(event="added", obstacle=_obstacle_public(o)))
                for ev in step.events:
                    out.extend(self._event(e, ev.t_s, *wire(ev)))
            self.t_s += dt
            self._k += 1
            if self._k % pose_every == 0:
                for e in self.entries:
                    out.extend(self._pose(e))
        return out

    def _start(self, e: _Entry) -> list[StreamMessage]:
        assert e.spec is not None
        e.mission_id = f"m-{e.robot_id}"
        e.sim.start_mission(e.spec, e.mission_id)
        ts, vs = e.sim.predicted_profile(0.0)
        return [
            MissionMsg(mission=self._mission(e, "running")),
            ProfileMsg(robot_id=e.robot_id, mission_id=e.mission_id, reason="planned",
                       t_s=ts, v_mps=vs),
        ]  # fmt: skip

    def _mission(self, e: _Entry, status: str) -> MissionPublic:
        assert e.spec is not None
        plan = e.sim.plan
        tel = e.sim.telemetry()
        return mission_public(
            id=e.mission_id, robot_id=e.robot_id, status=status, policy=e.spec.policy,
            start={"x": e.spec.start.x, "y": e.spec.start.y, "theta": e.spec.start.theta},
            waypoints=[{"x": w.x, "y": w.y, "theta": w.theta, "duration_s": w.duration_s}
                       for w in e.spec.waypoints],
            deadline_s=plan.deadline_s if plan else 0.0,
            margin_s=tel.margin_s, lateness_s=tel.lateness_s,
        )  # fmt: skip

    def _robot(self, e: _Entry) -> RobotPublic:
        tel = e.sim.telemetry()
        return RobotPublic.model_validate(
            {"id": e.robot_id, "pose": {"x": tel.x, "y": tel.y, "theta": tel.theta},
             "velocity": {"vx": tel.vx, "vy": tel.vy, "omega": tel.omega},
             "speed_mps": tel.speed_mps, "v_ref_mps": tel.v_ref_mps, "mode": tel.mode,
             "mission_id": e.mission_id, "leg": tel.leg, "t_s": tel.t_s,
             "margin_s": tel.margin_s, "lateness_s": tel.lateness_s, "worker": 0}
        )  # fmt: skip

    def _pose(self, e: _Entry) -> list[StreamMessage]:
        tel = e.sim.telemetry()
        out: list[StreamMessage] = [
            PoseMsg(
                robot_id=e.robot_id, mission_id=e.mission_id, t_s=tel.t_s, time=TIME,
                x=tel.x, y=tel.y, theta=tel.theta,
                velocity=Velocity(tel.vx, tel.vy, tel.omega), speed_mps=tel.speed_mps,
                v_ref_mps=tel.v_ref_mps, mode=tel.mode, leg=tel.leg, margin_s=tel.margin_s,
                lateness_s=tel.lateness_s,
            )
        ]  # fmt: skip
        margin = tel.margin_s
        if margin is not None and (margin < 0) != e.late and tel.mode != "done":
            e.late = margin < 0
            kind = "margin_negative" if e.late else "margin_recovered"
            text = (
                f"{e.robot_id} is predicted {-margin:.1f} s late"
                if e.late
                else f"{e.robot_id} is back within its margin ({margin:.1f} s)"
            )
            out.append(
                AlertMsg(type=kind, robot_id=e.robot_id, mission_id=e.mission_id,
                         t_s=tel.t_s, time=TIME, margin_s=margin,
                         predicted_lateness_s=max(0.0, -margin), message=text)
            )  # fmt: skip
        return out

    def _event(self, e: _Entry, t_s: float, kind: str, data: dict[str, Any]) -> list[StreamMessage]:
        if kind == "profile":
            return [
                ProfileMsg(robot_id=e.robot_id, mission_id=e.mission_id,
                           reason=data["reason"], t_s=data["t_s"], v_mps=data["v_mps"])
            ]  # fmt: skip
        out: list[StreamMessage] = [
            EventMsg(robot_id=e.robot_id, mission_id=e.mission_id, t_s=t_s, time=TIME,
                     kind=kind, data=data)
        ]  # fmt: skip
        if kind == "mission_completed":
            out.append(MissionMsg(mission=self._mission(e, "completed")))
        return out

    def _apply_actions(self, out: list[StreamMessage]) -> None:
        with self._lock:
            pending, self._pending = self._pending, []
        for action in pending:
            if action[0] == "remove_obstacle":
                for o in [o for o in self.world if o.id == action[1]]:
                    self.world.remove(o)
                    out.append(ObstacleMsg(event="removed", obstacle=_obstacle_public(o)))
            else:
                _, robot_id, ahead_m = action
                e = next(e for e in self.entries if e.robot_id == robot_id)
                pose = e.sim.pose()
                d = ahead_m + 0.4 + 0.4  # front of the chassis, then half the obstacle
                self._dropped += 1
                o = Obstacle(
                    f"drop-{self._dropped}",
                    Rect(pose.x + d * math.cos(pose.theta), pose.y + d * math.sin(pose.theta),
                         0.8, 0.8, pose.theta, "obstacle", "dropped"),
                    self.t_s,
                )  # fmt: skip
                self.world.append(o)
                out.append(ObstacleMsg(event="added", obstacle=_obstacle_public(o, robot_id)))


def _obstacle_public(o: Obstacle, robot_id: str | None = None) -> ObstaclePublic:
    return ObstaclePublic(
        id=o.id, x=o.rect.cx, y=o.rect.cy, yaw=o.rect.yaw, width_m=o.rect.width_m,
        depth_m=o.rect.length_m, lifetime_s=o.lifetime_s, appeared_at=TIME, robot_id=robot_id,
    )  # fmt: skip


def obstacle_history(model: ObstacleModel, map_name: str) -> dict[str, Any]:
    """`model` as GET /history/obstacles answers it: every zone of its grid, row by row."""
    prior = model.prior

    def zone(z: ZoneModel) -> dict[str, Any]:
        p50, p90 = z.blocking_quantiles([0.5, 0.9])
        return {
            "id": z.zone.id, "x0": z.zone.x0, "y0": z.zone.y0, "x1": z.zone.x1,
            "y1": z.zone.y1, "metres": round(z.metres, 1), "obstacles": z.obstacles,
            "waits": len(z.blockings), "rate_per_m": float(f"{z.rate_per_m:.6g}"),
            "blocking_p50_s": round(p50, 1), "blocking_p90_s": round(p90, 1),
            "history_weight": round(min(z.rate_weight, z.blocking_weight), 3),
            "enough": z.enough,
        }  # fmt: skip

    return {
        "map": map_name,
        "zone_m": model.grid.size_m,
        "prior": {
            "rate_per_m": float(f"{prior.rate_per_m:.6g}"),
            "metres": prior.metres,
            "blocking_median_s": round(prior.blocking_median_s, 2),
            "blocking_sigma": round(prior.blocking_sigma, 3),
            "weight": prior.weight,
        },
        "enough_weight": ENOUGH_WEIGHT,
        "zones": [zone(z) for z in model.all()],
    }


BUSY_ZONE = "z3-2"  # on the paper map: x 20 to 30 m, y 8 to 18 m
QUIET_ZONE = "z8-1"  # x 70 to 80 m, y -2 to 8 m
PARTLY_KNOWN = {"z2-1": 6, "z4-3": 8, "z5-4": 0, "z6-2": 3}  # obstacles met in 300 m each


def learned_obstacles(fab_map: FabMap) -> ObstacleModel:
    """A history learned on `fab_map`'s zones: BUSY_ZONE met 30 obstacles in 1000 m, 20 of
    them waited for 40 to 78 s; QUIET_ZONE 14 short waits in 4000 m (both enough history);
    PARTLY_KNOWN zones 300 m each, with a few obstacles or none (not enough yet); the rest
    none."""
    grid = ZoneGrid.of_map(fab_map)
    busy, quiet = grid.zone(BUSY_ZONE), grid.zone(QUIET_ZONE)
    waits = [Sighting(busy.x0 + 1.0 + 0.25 * k, busy.y0 + 5.0, "wait", 40.0 + 2.0 * k)
             for k in range(20)]  # fmt: skip
    bypasses = [Sighting(busy.x0 + 6.0 + 0.25 * k, busy.y0 + 5.0, "bypass_left") for k in range(10)]
    short = [Sighting(quiet.x0 + 2.0, quiet.y0 + 1.0 + 0.5 * k, "wait", 5.0) for k in range(14)]
    partly = []
    for zone, met in PARTLY_KNOWN.items():
        x, y = grid.zone(zone).centre
        partly += [Sighting(x, y, "wait" if k % 2 else "bypass_right", 30.0) for k in range(met)]
    travelled = {BUSY_ZONE: 1000.0, QUIET_ZONE: 4000.0} | dict.fromkeys(PARTLY_KNOWN, 300.0)
    return ObstacleModel.learn(grid, travelled, waits + bypasses + short + partly)
