"""The fleet: robots, missions and world obstacles in the API process, fed by the workers.

Everything here runs on the event loop. Workers send records (see `service.worker`);
the fleet turns them into live state, stream messages, alerts and history rows.
"""

from __future__ import annotations

import asyncio
import base64
import hashlib
import logging
import math
import re
import secrets
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

from service import store as db
from service.alerts import ON_TIME_TOLERANCE_S, AlertEngine
from service.clock import WorldClock, iso_from_unix
from service.errors import Conflict, Invalid, NotFound, field_error
from service.hub import Hub
from service.schemas import (
    MAX_CURSOR_SEQ,
    QUEUE_HORIZON_DAYS,
    TIME_MAX_UNIX,
    TIME_MIN_UNIX,
    MissionCreate,
    ObstacleCreate,
)
from service.settings import Settings
from service.store import Store
from service.worker import HISTORY, PUBLISH, TELEMETRY_FIELDS
from sim.params import RobotParams

log = logging.getLogger(__name__)

Message = dict[str, Any]
Sink = Callable[[Message], None]

MAX_TOMBSTONES = 10_000  # removed obstacle ids the workers are told never to resurrect
RETIRED_KEEP_S = 600.0  # [s] world time an expired obstacle is still sent to workers
SNAPSHOT_QUEUED_MAX = 100  # queued missions a snapshot lists; GET /missions pages the rest
ROBOT_FRONT_M = 0.4  # [m] centre to front: half the chassis length (sim.params.RobotParams)
# [m] closest two robot centres may be: the chassis diagonal, so that two footprints
# never overlap whatever their headings (0.97 m for the 0.80 x 0.55 m chassis)
ROBOT_CLEARANCE_M = math.hypot(RobotParams().length_m, RobotParams().width_m)


@dataclass(slots=True)
class RobotState:
    id: str
    worker: int
    pose: tuple[float, float, float]
    created_at: str
    tel: dict[str, Any] | None = None
    mission_id: str | None = None  # running (or starting) mission
    queue: deque[str] = field(default_factory=deque)  # queued mission ids, in order
    high_k: int = -1  # highest step whose records were handled
    replay_until: int = -1  # after a restart, records up to this step are repeats
    ckpt: tuple[int, float, bytes] | None = None  # (k, world_t_s, blob)
    profile: Message | None = None  # the latest profile message, for snapshots
    last_world_t: float = 0.0


@dataclass(slots=True)
class MissionState:
    row: dict[str, Any]  # the `missions` row, as stored
    legs: list[dict[str, Any]]  # the `legs` rows, as stored
    spec: Any  # sim.types.MissionSpec (start: where it was planned from)
    start_at_world: float | None = None
    started_world: float | None = None  # world time at its t_s = 0
    starting: bool = False  # the start command is out, no answer yet

    @property
    def id(self) -> str:
        mid: str = self.row["id"]
        return mid


def _finite(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def jsonable(value: Any) -> Any:
    """Plain JSON values: numpy scalars to floats, tuples to lists, NaN and inf to None."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        return _finite(float(value))
    if hasattr(value, "item"):  # numpy scalar
        return jsonable(value.item())
    if hasattr(value, "tolist"):  # numpy array
        return jsonable(value.tolist())
    return str(value)


def body_hash(raw: bytes) -> str:
    return hashlib.sha256(raw).hexdigest()


def _new_id(prefix: str) -> str:
    return f"{prefix}-{secrets.token_hex(6)}"


def _pose_dict(p: tuple[float, float, float]) -> dict[str, float]:
    return {"x": p[0], "y": p[1], "theta": p[2]}


def mission_public(
    row: dict[str, Any], legs: list[dict[str, Any]], events: list[dict[str, Any]] | None = None
) -> dict[str, Any]:
    """A mission as the API shows it, from its stored rows."""
    speed = row["speed"]
    t0 = row["started_unix"] if row["started_unix"] is not None else row["expected_start_unix"]

    def at(t_s: float | None) -> str | None:
        if t_s is None or t0 is None:
            return None
        return iso_in_bounds(t0 + t_s / speed)

    out_legs = []
    for leg in legs:
        actual = leg["actual_end_s"]
        out_legs.append(
            {
                "index": leg["idx"],
                "start": db.loads(leg["start_json"]),
                "end": db.loads(leg["end_json"]),
                "duration_s": leg["duration_s"],
                "distance_m": leg["distance_m"],
                "t_min_s": leg["t_min_s"],
                "t_min_max_s": leg["t_min_max_s"],
                "planned_start_s": leg["planned_start_s"],
                "planned_end_s": leg["planned_end_s"],
                "planned_start_at": at(leg["planned_start_s"]),
                "planned_end_at": at(leg["planned_end_s"]),
                "actual_end_s": actual,
                "actual_end_at": at(actual),
                "lateness_s": leg["lateness_s"],
            }
        )
    out: dict[str, Any] = {
        "id": row["id"],
        "robot_id": row["robot_id"],
        "status": row["status"],
        "policy": row["policy"],
        "start": db.loads(row["start_json"]),
        "waypoints": db.loads(row["waypoints_json"]),
        "disturbances": db.loads(row["disturbances_json"]),
        "legs": out_legs,
        "deadline_s": row["deadline_s"],
        "deadline_at": at(row["deadline_s"]),
        "margin_start_s": row["margin_start_s"],
        "margin_s": row["margin_s"],
        "lateness_s": row["lateness_s"],
        "leg": row["leg"],
        "t_s": row["t_s"],
        "created_at": row["created_at"],
        "start_at": row["start_at"],
        "started_at": row["started_at"],
        "ended_at": row["ended_at"],
        "reason": row["reason"],
    }
    if events is not None:
        out["events"] = events
    return out


def iso_in_bounds(unix_s: float) -> str | None:
    """ISO 8601 of `unix_s`, or None for a time outside what the API shows."""
    if not TIME_MIN_UNIX <= unix_s < TIME_MAX_UNIX:
        return None
    return iso_from_unix(unix_s)


def try_mission_public(
    row: dict[str, Any], legs: list[dict[str, Any]], events: list[dict[str, Any]] | None = None
) -> dict[str, Any] | None:
    """`mission_public`, or None (logged) for a row that cannot be shown: one bad row
    must not take a list, a snapshot or a stream down with it."""
    try:
        return mission_public(row, legs, events)
    except Exception:
        log.warning("Mission %r cannot be shown; it was left out.", row.get("id"), exc_info=True)
        return None


class Fleet:
    """The live state of robots, missions and obstacles, and what changes it."""

    def __init__(
        self,
        settings: Settings,
        clock: WorldClock,
        store: Store,
        hub: Hub,
        fab_map: Any,
    ) -> None:
        self.settings = settings
        self.clock = clock
        self.store = store
        self.hub = hub
        self.fab_map = fab_map
        self.alerts = AlertEngine(enter_s=0.0, recover_s=settings.margin_recover_s)
        self.pool: Any = None  # service.pool.WorkerPool, attached by `attach_pool`
        self.robots: dict[str, RobotState] = {}
        self.missions: dict[str, MissionState] = {}  # queued and running only
        self.obstacles: dict[str, Any] = {}  # id -> sim.types.Obstacle
        self.obstacle_meta: dict[str, dict[str, Any]] = {}  # id -> {robot_id, appeared_at}
        self.tombstones: deque[str] = deque(maxlen=MAX_TOMBSTONES)  # removed by an operator
        # Obstacles whose lifetime has passed on the world clock: gone from the API, but
        # still sent to workers for a while, for robots whose clocks lag the world's (and
        # for a restart that replays steps past a checkpoint).
        self.retired: dict[str, Any] = {}
        self.idempotency: dict[str, tuple[str, str]] = {}  # key -> (body hash, mission id)
        self.sinks: list[Sink] = []  # in-process consumers of every message (dashboard)
        self.worker_stats: dict[int, tuple[int, int]] = {}
        self.on_mission_ended: list[Callable[[str, str], None]] = []  # (robot_id, status)

    # --- lifecycle -----------------------------------------------------------------

    def attach_pool(self, pool: Any) -> None:
        self.pool = pool

    def load(self) -> None:
        """Restore robots and idempotency keys from the database; mark lost missions."""

        def job(conn: Any) -> tuple[list[Any], list[Any]]:
            now_iso = iso_from_unix(time.time())
            for mid in db.repair_unshowable_missions(conn, now_iso):
                log.warning("Mission %r had times that cannot be shown: marked failed.", mid)
            # A mission that was queued or running when the last process ended did not
            # finish: it ends `interrupted`, at the time of its last telemetry.
            conn.execute(
                "UPDATE missions SET status = 'interrupted', "
                "ended_at = COALESCE(last_seen_at, started_at, created_at), "
                "ended_unix = COALESCE(started_unix + t_s / speed, created_unix), "
                "lateness_s = NULL, "
                "reason = 'The service stopped before the mission ended (noticed at "
                + now_iso
                + ").' WHERE status IN ('queued', 'running')"
            )
            robots = conn.execute(
                "SELECT id, x, y, theta, created_at FROM robots WHERE removed_at IS NULL "
                "ORDER BY created_at"
            ).fetchall()
            keys = conn.execute(
                "SELECT idempotency_key, body_hash, id FROM missions "
                "WHERE idempotency_key IS NOT NULL"
            ).fetchall()
            return robots, keys

        robots, keys = self.store.call_blocking(job)
        for key, h, mid in keys:
            self.idempotency[key] = (h, mid)
        for r in robots:
            self._place_robot(r["id"], (r["x"], r["y"], r["theta"]), r["created_at"])

    def _place_robot(self, robot_id: str, pose: tuple[float, float, float], created: str) -> None:
        index = self.pool.least_loaded()
        self.robots[robot_id] = RobotState(robot_id, index, pose, created)
        self.pool.workers[index].robots.add(robot_id)
        self.pool.send(index, ("add", robot_id, pose))

    # --- publishing ----------------------------------------------------------------

    def _emit(self, topic: str, msg: Message) -> None:
        self.hub.publish(topic, msg)
        for sink in self.sinks:
            try:
                sink(msg)
            except Exception:  # a consumer's bug must not stop the fleet
                log.exception("A stream consumer failed on a %s message.", msg.get("type"))

    def _emit_alerts(self, alerts: Iterable[dict[str, Any]]) -> None:
        for a in alerts:
            self.store.submit_sql(
                "INSERT INTO alerts (type, robot_id, mission_id, t_s, time, margin_s, "
                "predicted_lateness_s, message) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    a["type"],
                    a["robot_id"],
                    a["mission_id"],
                    a["t_s"],
                    a["time"],
                    a["margin_s"],
                    a["predicted_lateness_s"],
                    a["message"],
                ),
            )
            self._emit("alerts", a)
            if a["type"] in ("margin_negative", "margin_recovered") and a["mission_id"]:
                self._record_event(
                    a["robot_id"],
                    a["mission_id"],
                    a["t_s"],
                    a["time"],
                    a["type"],
                    {"margin_s": a["margin_s"]},
                )

    def _record_event(
        self,
        robot_id: str,
        mission_id: str | None,
        t_s: float | None,
        time_iso: str,
        kind: str,
        data: dict[str, Any],
        publish: bool = True,
    ) -> None:
        data = jsonable(data)
        self.store.submit_sql(
            "INSERT INTO events (mission_id, robot_id, t_s, time, kind, data_json) "
            "VALUES (?, ?, ?, ?, ?, ?)",
            (mission_id, robot_id, t_s, time_iso, kind, db.dumps(data)),
        )
        if publish:
            self._emit(
                "telemetry",
                {
                    "type": "event",
                    "robot_id": robot_id,
                    "mission_id": mission_id,
                    "t_s": t_s,
                    "time": time_iso,
                    "kind": kind,
                    "data": data,
                },
            )

    def _publish_mission(self, m: MissionState) -> None:
        shown = try_mission_public(m.row, m.legs)
        if shown is not None:
            self._emit("telemetry", {"type": "mission", "mission": shown})

    def _save_mission(self, m: MissionState, *columns: str) -> None:
        cols = columns or tuple(k for k in m.row if k != "seq")
        sets = ", ".join(f"{c} = ?" for c in cols)
        self.store.submit_sql(
            f"UPDATE missions SET {sets} WHERE id = ?", [*(m.row[c] for c in cols), m.id]
        )

    # --- robots --------------------------------------------------------------------

    def robot_public(self, robot_id: str) -> dict[str, Any]:
        r = self.robots.get(robot_id)
        if r is None:
            raise NotFound(f"There is no robot {robot_id!r}.")
        return self._robot_public(r)

    def _robot_public(self, r: RobotState) -> dict[str, Any]:
        tel = r.tel or {}
        running = r.mission_id is not None and not self.missions[r.mission_id].starting
        x, y, theta = r.pose
        return {
            "id": r.id,
            "pose": {"x": x, "y": y, "theta": theta},
            "velocity": {
                "vx": tel.get("vx") or 0.0,
                "vy": tel.get("vy") or 0.0,
                "omega": tel.get("omega") or 0.0,
            },
            "speed_mps": tel.get("speed_mps") or 0.0,
            "v_ref_mps": tel.get("v_ref_mps") if running else None,
            "mode": tel.get("mode", "idle") if running else "idle",
            "mission_id": r.mission_id if running else None,
            "leg": tel.get("leg") if running else None,
            "t_s": tel.get("t_s") if running else None,
            "margin_s": tel.get("margin_s") if running else None,
            "lateness_s": tel.get("lateness_s") if running else None,
            "worker": r.worker,
        }

    def robots_public(self) -> list[dict[str, Any]]:
        return [self._robot_public(r) for r in self.robots.values()]

    async def add_robot(self, robot_id: str, pose: tuple[float, float, float]) -> dict[str, Any]:
        if robot_id in self.robots:
            raise Conflict(f"Robot {robot_id!r} already exists.")
        problems = self._pose_problems(("body", "pose"), pose)
        if problems:
            raise Invalid(problems)
        other = robot_in_the_way(self.robots.values(), pose)
        if other is not None:
            raise Conflict(
                f"Robot {other.id!r} is at ({other.pose[0]:.2f}, {other.pose[1]:.2f}), within "
                f"{ROBOT_CLEARANCE_M:.2f} m of ({pose[0]:g}, {pose[1]:g}): put robot "
                f"{robot_id!r} somewhere else, or remove {other.id!r} first."
            )
        created = iso_from_unix(time.time())

        def job(conn: Any) -> None:
            conn.execute(
                "INSERT INTO robots (id, x, y, theta, created_at) VALUES (?, ?, ?, ?, ?) "
                "ON CONFLICT (id) DO UPDATE SET x = excluded.x, y = excluded.y, "
                "theta = excluded.theta, created_at = excluded.created_at, removed_at = NULL",
                (robot_id, *pose, created),
            )

        self._place_robot(robot_id, pose, created)
        await self.store.call(job)
        return self._robot_public(self.robots[robot_id])

    async def remove_robot(self, robot_id: str) -> None:
        r = self.robots.get(robot_id)
        if r is None:
            raise NotFound(f"There is no robot {robot_id!r}.")
        if r.mission_id is not None or r.queue:
            busy = r.mission_id or r.queue[0]
            raise Conflict(
                f"Robot {robot_id!r} has mission {busy!r} running or queued: cancel its "
                "missions before removing it."
            )
        del self.robots[robot_id]
        self.pool.workers[r.worker].robots.discard(robot_id)
        self.pool.send(r.worker, ("remove", robot_id))
        now = iso_from_unix(time.time())
        await self.store.call(
            lambda c: c.execute("UPDATE robots SET removed_at = ? WHERE id = ?", (now, robot_id))
        )

    def reset_robot(self, robot_id: str, pose: tuple[float, float, float]) -> None:
        """Put an idle robot back at `pose` (the demo does this between runs)."""
        r = self.robots[robot_id]
        if r.mission_id is not None:
            raise Conflict(f"Robot {robot_id!r} is running a mission.")
        r.pose = pose
        r.tel = None
        r.ckpt = None
        self.pool.send(r.worker, ("reset", robot_id, pose))

    def _pose_problems(
        self, loc: tuple[str | int, ...], pose: tuple[float, float, float]
    ) -> list[dict[str, Any]]:
        x, y = pose[0], pose[1]
        outside = outside_map_error(self.fab_map, loc, x, y, _pose_dict(pose))
        if outside is not None:
            return [outside]
        if not self.fab_map.is_free(x, y, 0.0):
            return [
                field_error(
                    loc,
                    f"({x:g}, {y:g}) is inside a fixture of the map {self.fab_map.name!r}.",
                    _pose_dict(pose),
                    "not_free",
                )
            ]
        return []

    # --- missions ------------------------------------------------------------------

    def _plan_start(self, r: RobotState) -> tuple[float, float, float]:
        """Where the robot's next mission starts: where its queue ends, or where it is."""
        last = r.queue[-1] if r.queue else r.mission_id
        if last is not None:
            m = self.missions[last]
            wp = m.spec.waypoints[-1]
            return (wp.x, wp.y, wp.theta)
        return r.pose

    def _reestimate_queue(self, r: RobotState, end_unix: float) -> None:
        """The robot's mission has started: its queue now starts from that mission's real
        deadline, not from the estimate made when each was queued."""
        for mid in r.queue:
            q = self.missions[mid]
            begin = end_unix
            if q.start_at_world is not None:
                begin = max(begin, self.clock.wall_of(q.start_at_world))
            if q.row["expected_start_unix"] != begin:
                q.row["expected_start_unix"] = begin
                self._save_mission(q, "expected_start_unix")
            end_unix = begin + q.row["deadline_s"] / q.row["speed"]

    def _expected_end_world(self, r: RobotState) -> float:
        """When the robot's queue is expected to be done, in world time."""
        t = self.clock.now()
        for mid in [*([r.mission_id] if r.mission_id else []), *r.queue]:
            m = self.missions[mid]
            begin = m.started_world if m.started_world is not None else t
            if m.start_at_world is not None and m.started_world is None:
                begin = max(begin, m.start_at_world)
            t = max(t, begin + m.row["deadline_s"])
        return t

    async def create_mission(
        self, body: MissionCreate, raw_hash: str, idempotency_key: str | None
    ) -> tuple[dict[str, Any], bool]:
        """Validate, plan and queue a mission; (mission, created). Raises on bad input."""
        if idempotency_key is not None:
            seen = self.idempotency.get(idempotency_key)
            if seen is not None:
                if seen[0] != raw_hash:
                    raise Conflict(
                        f"Idempotency-Key {idempotency_key!r} was already used with another "
                        f"body (mission {seen[1]!r}): use a new key for a new mission."
                    )
                return await self.get_mission(seen[1], with_events=False), False
        r = self.robots.get(body.robot_id)
        if r is None:
            raise NotFound(f"There is no robot {body.robot_id!r}.")
        from sim.planning import PlanError, check_on_map, plan_mission
        from sim.types import Disturbance, MissionSpec, Pose, Waypoint

        start = self._plan_start(r)
        if (
            body.start is not None
            and math.hypot(body.start.x - start[0], body.start.y - start[1]) > 0.1
        ):
            raise Invalid(
                [
                    field_error(
                        ("body", "start"),
                        f"start ({body.start.x:g}, {body.start.y:g}) is not where the mission "
                        f"would begin: robot {r.id} is (or its queue ends) at "
                        f"({start[0]:.2f}, {start[1]:.2f}); leave start out.",
                        body.start.model_dump(),
                        "start_mismatch",
                    )
                ]
            )
        spec = MissionSpec(
            start=Pose(*start),
            waypoints=tuple(Waypoint(w.x, w.y, w.theta, w.duration_s) for w in body.waypoints),
            policy=body.policy,
            disturbances=tuple(Disturbance(**d.model_dump()) for d in body.disturbances),
        )
        on_map = [_problem_error(p) for p in check_on_map(spec, self.fab_map)]
        for i, d in enumerate(body.disturbances):
            if d.x is not None and d.y is not None:
                err = outside_map_error(
                    self.fab_map, ("body", "disturbances", i), d.x, d.y, d.model_dump()
                )
                on_map += [err] if err is not None else []
        if on_map:
            raise Invalid(on_map)
        try:
            plan = plan_mission(spec)
        except PlanError as exc:
            raise Invalid(_plan_problems(exc, body)) from exc

        if idempotency_key is not None and idempotency_key in self.idempotency:
            # Another request with this key got here first while we planned.
            return await self.create_mission(body, raw_hash, idempotency_key)
        mid = _new_id("m")
        now_unix = time.time()
        start_at_world = None
        start_at_iso = None
        if body.start_at is not None:
            start_at_unix = _unix(body.start_at)
            start_at_world = self.clock.world_of_unix(start_at_unix)
            start_at_iso = iso_from_unix(start_at_unix)
        expected = max(self._expected_end_world(r), start_at_world or -math.inf)
        too_late = queue_horizon_error(
            self.clock.wall_of(expected) + plan.deadline_s / self.clock.speed, now_unix
        )
        if too_late is not None:
            raise Invalid([too_late])
        row: dict[str, Any] = {
            "id": mid,
            "robot_id": r.id,
            "status": "queued",
            "policy": body.policy,
            "start_json": db.dumps(_pose_dict(start)),
            "waypoints_json": db.dumps([w.model_dump() for w in body.waypoints]),
            "disturbances_json": db.dumps(
                [d.model_dump(exclude_none=True) for d in body.disturbances]
            ),
            "deadline_s": plan.deadline_s,
            "margin_start_s": plan.margin_start_s,
            "speed": self.clock.speed,
            "margin_s": plan.margin_start_s,
            "lateness_s": None,
            "leg": None,
            "t_s": None,
            "created_at": iso_from_unix(now_unix),
            "created_unix": now_unix,
            "start_at": start_at_iso,
            "expected_start_unix": self.clock.wall_of(expected),
            "started_at": None,
            "started_unix": None,
            "ended_at": None,
            "ended_unix": None,
            "last_seen_at": None,
            "reason": None,
            "idempotency_key": idempotency_key,
            "body_hash": raw_hash if idempotency_key else None,
        }
        m = MissionState(row=row, legs=_leg_rows(mid, plan), spec=spec)
        m.start_at_world = start_at_world
        self.missions[mid] = m
        r.queue.append(mid)
        if idempotency_key is not None:
            self.idempotency[idempotency_key] = (raw_hash, mid)
        legs = list(m.legs)

        def job(conn: Any) -> None:
            cols = list(row)
            conn.execute(
                f"INSERT INTO missions ({', '.join(cols)}) VALUES ({', '.join('?' * len(cols))})",
                [row[c] for c in cols],
            )
            lcols = list(legs[0])
            conn.executemany(
                f"INSERT INTO legs ({', '.join(lcols)}) VALUES ({', '.join('?' * len(lcols))})",
                [[leg[c] for c in lcols] for leg in legs],
            )

        await self.store.call(job)
        self._publish_mission(m)
        self._maybe_start(r)
        return mission_public(m.row, m.legs), True

    def _maybe_start(self, r: RobotState) -> None:
        if r.mission_id is not None or not r.queue:
            return
        m = self.missions[r.queue[0]]
        if m.start_at_world is not None and m.start_at_world > self.clock.now():
            return  # the ticker starts it when its time comes
        r.queue.popleft()
        r.mission_id = m.id
        m.starting = True
        self.pool.send(r.worker, ("start", r.id, m.id, m.spec))

    async def cancel_mission(self, mission_id: str) -> dict[str, Any]:
        m = self.missions.get(mission_id)
        if m is None:
            found = await self.get_mission(mission_id, with_events=False)
            raise Conflict(
                f"Mission {mission_id!r} has already ended ({found['status']}): there is "
                "nothing to cancel."
            )
        r = self.robots[m.row["robot_id"]]
        t_s = r.tel.get("t_s") if (r.tel and r.mission_id == mission_id) else None
        if r.mission_id == mission_id:
            self.pool.send(r.worker, ("cancel", r.id, mission_id))
            r.mission_id = None
        else:
            r.queue.remove(mission_id)
        self._end_mission(m, "cancelled", t_s, None, "Cancelled through the API.")
        self._maybe_start(r)
        return mission_public(m.row, m.legs)

    def _end_mission(
        self,
        m: MissionState,
        status: str,
        t_s: float | None,
        lateness_s: float | None,
        reason: str | None,
    ) -> None:
        now_unix = time.time()
        if m.started_world is not None and t_s is not None:
            now_unix = self.clock.wall_of(m.started_world + t_s)
        m.row.update(
            status=status,
            lateness_s=lateness_s,
            ended_at=iso_from_unix(now_unix),
            ended_unix=now_unix,
            reason=reason,
            t_s=t_s if t_s is not None else m.row["t_s"],
        )
        m.starting = False
        self._save_mission(m)
        self.missions.pop(m.id, None)
        self.alerts.forget(m.id)
        self._publish_mission(m)
        for cb in self.on_mission_ended:
            cb(m.row["robot_id"], status)

    async def get_mission(self, mission_id: str, with_events: bool = True) -> dict[str, Any]:
        live = self.missions.get(mission_id)

        def job(conn: Any) -> tuple[Any, list[Any], list[Any]]:
            row = conn.execute("SELECT * FROM missions WHERE id = ?", (mission_id,)).fetchone()
            legs = conn.execute(
                "SELECT * FROM legs WHERE mission_id = ? ORDER BY idx", (mission_id,)
            ).fetchall()
            events = (
                conn.execute(
                    "SELECT t_s, time, kind, data_json FROM events WHERE mission_id = ? "
                    "ORDER BY id",
                    (mission_id,),
                ).fetchall()
                if with_events
                else []
            )
            return row, legs, events

        row, legs, events = await self.store.call(job)
        if row is None and live is None:
            raise NotFound(f"There is no mission {mission_id!r}.")
        ev = (
            [
                {"t_s": e["t_s"], "time": e["time"], "kind": e["kind"], "data": db.loads(e[3])}
                for e in events
            ]
            if with_events
            else None
        )
        shown = (
            try_mission_public(live.row, live.legs, ev)
            if live is not None
            else try_mission_public(dict(row), [dict(x) for x in legs], ev)
        )
        if shown is None:
            raise Conflict(
                f"Mission {mission_id!r} is stored in a form this version cannot show; "
                "the service log has the details."
            )
        return shown

    async def list_missions(
        self,
        robot_id: str | None,
        status: str | None,
        since: datetime | None,
        limit: int,
        cursor: str | None,
    ) -> dict[str, Any]:
        where: list[str] = ["1 = 1"]
        params: list[Any] = []
        if robot_id is not None:
            where.append("robot_id = ?")
            params.append(robot_id)
        if status is not None:
            where.append("status = ?")
            params.append(status)
        if since is not None:
            where.append("created_unix >= ?")
            params.append(_unix(since))
        if cursor is not None:
            where.append("seq < ?")
            params.append(decode_cursor(cursor))

        def job(conn: Any) -> tuple[list[Any], list[Any]]:
            rows = conn.execute(
                f"SELECT * FROM missions WHERE {' AND '.join(where)} ORDER BY seq DESC LIMIT ?",
                [*params, limit + 1],
            ).fetchall()
            ids = [r["id"] for r in rows[:limit]]
            legs = (
                conn.execute(
                    f"SELECT * FROM legs WHERE mission_id IN ({', '.join('?' * len(ids))}) "
                    "ORDER BY mission_id, idx",
                    ids,
                ).fetchall()
                if ids
                else []
            )
            return rows, legs

        rows, legs = await self.store.call(job)
        by_mission: dict[str, list[dict[str, Any]]] = {}
        for leg in legs:
            by_mission.setdefault(leg["mission_id"], []).append(dict(leg))
        out = []
        skipped = 0
        for row in rows[:limit]:
            live = self.missions.get(row["id"])
            shown = (
                try_mission_public(live.row, live.legs)
                if live is not None
                else try_mission_public(dict(row), by_mission.get(row["id"], []))
            )
            if shown is None:
                skipped += 1
            else:
                out.append(shown)
        next_cursor = encode_cursor(rows[limit - 1]["seq"]) if len(rows) > limit else None
        return {"missions": out, "next_cursor": next_cursor, "skipped": skipped}

    # --- obstacles -----------------------------------------------------------------

    def obstacle_public(self, o: Any) -> dict[str, Any]:
        meta = self.obstacle_meta.get(o.id, {})
        return {
            "id": o.id,
            "x": o.rect.cx,
            "y": o.rect.cy,
            "yaw": o.rect.yaw,
            "width_m": o.rect.width_m,
            "depth_m": o.rect.length_m,
            "lifetime_s": o.lifetime_s,
            "appeared_at": meta.get("appeared_at") or self.clock.iso(o.appeared_s),
            "robot_id": meta.get("robot_id"),
        }

    def obstacles_public(self) -> list[dict[str, Any]]:
        return [self.obstacle_public(o) for o in self.obstacles.values()]

    def add_obstacle(self, body: ObstacleCreate) -> dict[str, Any]:
        from sim.types import Obstacle, Rect

        if body.robot_id is not None:
            r = self.robots.get(body.robot_id)
            if r is None:
                raise NotFound(f"There is no robot {body.robot_id!r}.")
            assert body.ahead_m is not None
            cx, cy, yaw = self._ahead_of(r, body.ahead_m, body.offset_m, body.depth_m)
            outside = outside_map_error(self.fab_map, ("body", "ahead_m"), cx, cy, body.ahead_m)
            if outside is not None:
                raise Invalid([outside])
        else:
            assert body.x is not None and body.y is not None
            cx, cy, yaw = body.x, body.y, body.yaw
            outside = outside_map_error(self.fab_map, ("body",), cx, cy, {"x": body.x, "y": body.y})
            if outside is not None:
                raise Invalid([outside])
        now = self.clock.now()
        o = Obstacle(
            id=_new_id("o"),
            rect=Rect(cx, cy, body.depth_m, body.width_m, yaw, kind="obstacle", name="api"),
            appeared_s=now,
            lifetime_s=body.lifetime_s,
        )
        self._add_obstacle(o, body.robot_id)
        return self.obstacle_public(o)

    def _ahead_of(
        self, r: RobotState, ahead_m: float, offset_m: float, depth_m: float
    ) -> tuple[float, ...]:
        """The centre of an obstacle whose near face is `ahead_m` in front of the robot,
        on its current leg (or along its heading when idle), as the sim places them."""
        x, y, theta = r.pose
        heading = theta
        if r.mission_id is not None and r.tel and r.tel.get("leg") is not None:
            m = self.missions[r.mission_id]
            legs = m.legs
            leg = legs[max(0, min(int(r.tel["leg"]) - 1, len(legs) - 1))]  # leg is 1-based
            s, e = db.loads(leg["start_json"]), db.loads(leg["end_json"])
            heading = math.atan2(e["y"] - s["y"], e["x"] - s["x"])
            # Project the robot onto the leg's line, so the obstacle sits on the path.
            ux, uy = math.cos(heading), math.sin(heading)
            along = (x - s["x"]) * ux + (y - s["y"]) * uy
            x, y = s["x"] + along * ux, s["y"] + along * uy
        d = ROBOT_FRONT_M + ahead_m + depth_m / 2
        cx = x + d * math.cos(heading) - offset_m * math.sin(heading)
        cy = y + d * math.sin(heading) + offset_m * math.cos(heading)
        return cx, cy, heading

    def _add_obstacle(self, o: Any, robot_id: str | None) -> None:
        if o.id in self.obstacles or o.id in self.tombstones or o.id in self.retired:
            return
        self.obstacles[o.id] = o
        self.obstacle_meta[o.id] = {
            "robot_id": robot_id,
            "appeared_at": self.clock.iso(o.appeared_s),
        }
        self._broadcast_obstacles()
        self._emit(
            "telemetry", {"type": "obstacle", "event": "added", "obstacle": self.obstacle_public(o)}
        )

    def remove_obstacle(self, obstacle_id: str) -> None:
        o = self.obstacles.get(obstacle_id)
        if o is None:
            raise NotFound(f"There is no obstacle {obstacle_id!r}.")
        public = self.obstacle_public(o)
        del self.obstacles[obstacle_id]
        self.obstacle_meta.pop(obstacle_id, None)
        self.tombstones.append(obstacle_id)
        self._broadcast_obstacles()
        self._emit("telemetry", {"type": "obstacle", "event": "removed", "obstacle": public})

    def _broadcast_obstacles(self) -> None:
        shared = [*self.obstacles.values(), *self.retired.values()]
        removed = list(self.tombstones)
        for w in self.pool.workers:
            self.pool.send(w.index, ("obstacles", shared, removed))

    def expire_obstacles(self) -> None:
        now = self.clock.now()
        for o in list(self.obstacles.values()):
            if o.lifetime_s is not None and now >= o.appeared_s + o.lifetime_s:
                public = self.obstacle_public(o)
                del self.obstacles[o.id]
                self.obstacle_meta.pop(o.id, None)
                self.retired[o.id] = o
                self._emit(
                    "telemetry", {"type": "obstacle", "event": "removed", "obstacle": public}
                )
        for oid, o in list(self.retired.items()):
            if now >= o.appeared_s + o.lifetime_s + RETIRED_KEEP_S:
                del self.retired[oid]

    # --- ticker --------------------------------------------------------------------

    def tick(self) -> None:
        """Periodic housekeeping: due queued missions, expired obstacles."""
        self.expire_obstacles()
        for r in self.robots.values():
            self._maybe_start(r)

    # --- worker records ------------------------------------------------------------

    def on_batch(self, index: int, generation: int, batch: list[tuple[Any, ...]]) -> None:
        if self.pool is None or self.pool.workers[index].generation != generation:
            return  # from a process that has since been replaced
        for rec in batch:
            try:
                self._on_record(index, rec)
            except Exception:
                log.exception("Could not handle the worker record %r.", rec[:3])

    def _on_record(self, index: int, rec: tuple[Any, ...]) -> None:
        kind = rec[0]
        if kind == "stats":
            self.worker_stats[index] = (rec[1], rec[2])
            return
        r = self.robots.get(rec[1])
        if r is None:
            return
        if kind in ("tel", "evt", "spawn", "ckpt"):
            k = rec[2]
            if k <= r.replay_until:
                return
            r.high_k = max(r.high_k, k)
        if kind == "tel":
            self._on_telemetry(r, rec[3], rec[4])
        elif kind == "evt":
            self._on_event(r, rec[3], rec[4], rec[5], rec[6])
        elif kind == "spawn":
            self._add_obstacle(rec[3], r.id)
        elif kind == "ckpt":
            r.ckpt = (rec[2], rec[3], rec[4])
            r.last_world_t = rec[3]
        elif kind == "started":
            self._on_started(r, rec[2], rec[3], rec[4])
        elif kind == "start_failed":
            self._on_start_failed(r, rec[2], rec[3], rec[4])

    def _on_started(self, r: RobotState, mission_id: str, plan: Any, world_t: float) -> None:
        m = self.missions.get(mission_id)
        if m is None or r.mission_id != mission_id:
            return  # cancelled before it started: the cancel is on its way
        m.starting = False
        m.started_world = world_t
        started_unix = self.clock.wall_of(world_t)
        m.row.update(
            status="running",
            started_unix=started_unix,
            started_at=iso_from_unix(started_unix),
            start_json=db.dumps(_pose_dict(r.pose)),
            deadline_s=plan.deadline_s,
            margin_start_s=plan.margin_start_s,
            margin_s=plan.margin_start_s,
            t_s=0.0,
            leg=1,
        )
        m.legs = _leg_rows(mission_id, plan)
        self._save_mission(m)
        self._reestimate_queue(r, started_unix + plan.deadline_s / self.clock.speed)
        legs = list(m.legs)

        def job(conn: Any) -> None:
            conn.execute("DELETE FROM legs WHERE mission_id = ?", (mission_id,))
            lcols = list(legs[0])
            conn.executemany(
                f"INSERT INTO legs ({', '.join(lcols)}) VALUES ({', '.join('?' * len(lcols))})",
                [[leg[c] for c in lcols] for leg in legs],
            )

        self.store.submit(job)
        self._publish_mission(m)

    def _on_start_failed(
        self, r: RobotState, mission_id: str, message: str, problems: list[dict[str, Any]]
    ) -> None:
        m = self.missions.get(mission_id)
        if m is None:
            return
        if r.mission_id == mission_id:
            r.mission_id = None
        # The robot is not where the mission was checked from (after a cancel, say): the
        # plan from its real pose failed the map or t_min check, so it never drives it.
        reason = f"The plan failed from the robot's actual pose: {message}"
        pose = _pose_dict(r.pose)
        self._record_event(
            r.id,
            mission_id,
            None,
            iso_from_unix(time.time()),
            "mission_failed",
            {"reason": reason, "pose": pose, "problems": problems},
        )
        self._end_mission(m, "failed", None, None, reason)
        self._maybe_start(r)

    def _mission_time(self, m: MissionState | None, t_s: float | None) -> str:
        if m is not None and m.started_world is not None and t_s is not None:
            return self.clock.iso(m.started_world + t_s)
        return iso_from_unix(time.time())

    def _on_telemetry(self, r: RobotState, values: tuple[Any, ...], flags: int) -> None:
        tel = {k: _finite(v) for k, v in zip(TELEMETRY_FIELDS, values, strict=True)}
        r.tel = tel
        r.pose = (tel["x"], tel["y"], tel["theta"])
        mid = tel["mission_id"]
        m = self.missions.get(mid) if mid is not None else None
        if m is None or m.starting or r.mission_id != mid:
            m = None
        t_s = tel["t_s"] if m is not None else None
        when = self._mission_time(m, t_s)
        if m is not None:
            margin = tel["margin_s"]
            m.row.update(
                margin_s=margin,
                lateness_s=None if margin is None else max(0.0, -margin),
                leg=tel["leg"],
                t_s=t_s,
                last_seen_at=when,
            )
            if t_s is not None:
                self._emit_alerts(
                    self.alerts.on_sample(r.id, m.id, t_s, when, margin, m.row["deadline_s"])
                )
        if flags & PUBLISH:
            self._emit(
                "telemetry",
                {
                    "type": "pose",
                    "robot_id": r.id,
                    "mission_id": m.id if m is not None else None,
                    "t_s": t_s,
                    "time": when,
                    "x": tel["x"],
                    "y": tel["y"],
                    "theta": tel["theta"],
                    "velocity": {"vx": tel["vx"], "vy": tel["vy"], "omega": tel["omega"]},
                    "speed_mps": tel["speed_mps"],
                    "v_ref_mps": tel["v_ref_mps"],
                    "mode": tel["mode"] if m is not None else "idle",
                    "leg": tel["leg"] if m is not None else None,
                    "margin_s": tel["margin_s"] if m is not None else None,
                    "lateness_s": tel["lateness_s"] if m is not None else None,
                },
            )
        if flags & HISTORY:
            unix = time.time() if m is None else self.clock.wall_of(m.started_world + t_s)  # type: ignore[operator]
            self.store.submit_sql(
                "INSERT INTO telemetry (mission_id, robot_id, t_s, time, unix, x, y, theta, "
                "speed_mps, mode, leg, margin_s, lateness_s) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    m.id if m else None,
                    r.id,
                    t_s,
                    when,
                    unix,
                    tel["x"],
                    tel["y"],
                    tel["theta"],
                    tel["speed_mps"] or 0.0,
                    tel["mode"] or "idle",
                    tel["leg"],
                    tel["margin_s"],
                    tel["lateness_s"],
                ),
            )
            self.store.submit_sql(
                "UPDATE robots SET x = ?, y = ?, theta = ? WHERE id = ?", (*r.pose, r.id)
            )
            if m is not None:
                self._save_mission(m, "margin_s", "lateness_s", "leg", "t_s", "last_seen_at")

    def _on_event(
        self, r: RobotState, mission_id: str | None, t_s: float, kind: str, data: dict[str, Any]
    ) -> None:
        m = self.missions.get(mission_id) if mission_id is not None else None
        when = self._mission_time(m, t_s)
        data = jsonable(data)
        if kind == "profile":
            msg = {
                "type": "profile",
                "robot_id": r.id,
                "mission_id": mission_id,
                "reason": data.get("reason"),
                "t_s": data.get("t_s", []),
                "v_mps": data.get("v_mps", []),
            }
            r.profile = msg
            self._emit("telemetry", msg)
            return  # the speed samples are too bulky for the history; replans are kept
        self._record_event(r.id, mission_id, t_s, when, kind, data)
        if m is None:
            return
        if kind == "leg_completed":
            idx = int(data.get("index", 0))  # 1-based, as everywhere on the API
            if 1 <= idx <= len(m.legs):
                leg = m.legs[idx - 1]
                leg["actual_end_s"] = data.get("actual_end_s")
                lateness = data.get("lateness_s")
                leg["lateness_s"] = None if lateness is None else max(0.0, float(lateness))
                self.store.submit_sql(
                    "UPDATE legs SET actual_end_s = ?, lateness_s = ? "
                    "WHERE mission_id = ? AND idx = ?",
                    (leg["actual_end_s"], leg["lateness_s"], m.id, idx),
                )
        elif kind == "mission_completed":
            final = data.get("final_lateness_s")
            lateness = max(0.0, float(final)) if final is not None else 0.0
            for i, leg_data in enumerate(data.get("legs") or []):
                if (
                    isinstance(leg_data, dict)
                    and i < len(m.legs)
                    and m.legs[i]["actual_end_s"] is None
                ):
                    m.legs[i]["actual_end_s"] = leg_data.get("actual_end_s")
                    lat = leg_data.get("lateness_s")
                    m.legs[i]["lateness_s"] = None if lat is None else max(0.0, float(lat))
            if r.mission_id == m.id:
                r.mission_id = None
            self._emit_alerts(self.alerts.on_completed(r.id, m.id, t_s, when, lateness))
            m.row["margin_s"] = -lateness if lateness > 0 else m.row["margin_s"]
            self._end_mission(m, "completed", t_s, lateness, None)
            self._maybe_start(r)

    # --- worker faults -------------------------------------------------------------

    def on_death(self, index: int, generation: int, exitcode: int | None) -> None:
        pool = self.pool
        if pool is None or pool._stopping or pool.workers[index].generation != generation:
            return
        old_pid = pool.workers[index].pid
        new = pool.restart(index)
        log.warning(
            "Worker %d (pid %s) died with exit code %s; restarted as pid %s.",
            index,
            old_pid,
            exitcode,
            new.pid,
        )
        for rid in sorted(new.robots):
            r = self.robots.get(rid)
            if r is None:
                continue
            r.replay_until = r.high_k
            if r.ckpt is not None:
                k, world_t, blob = r.ckpt
                mid = (
                    r.mission_id
                    if r.mission_id and not self.missions[r.mission_id].starting
                    else None
                )
                pool.send(index, ("restore", rid, blob, k, world_t, mid))
            else:
                pool.send(index, ("add", rid, r.pose))
            m = self.missions.get(r.mission_id) if r.mission_id else None
            if m is None or m.starting:
                pool.send(index, ("cancel", rid, None))  # a checkpoint may predate a cancel
            if m is not None and m.starting:
                pool.send(index, ("start", rid, m.id, m.spec))
            ckpt_t = None
            if m is not None and m.started_world is not None and r.ckpt is not None:
                ckpt_t = max(0.0, r.ckpt[1] - m.started_world)
            when = self._mission_time(m, m.row["t_s"] if m else None)
            message = (
                f"Worker {index} (pid {old_pid}) running robot {rid} died (exit code "
                f"{exitcode}); it was restarted as pid {new.pid}"
                + (
                    f" and mission {m.id} goes on from its checkpoint at t = {ckpt_t:.1f} s."
                    if m is not None and ckpt_t is not None
                    else "."
                )
            )
            if m is not None:
                self._record_event(
                    rid,
                    m.id,
                    m.row["t_s"],
                    when,
                    "worker_failed",
                    {
                        "worker": index,
                        "pid": old_pid,
                        "exitcode": exitcode,
                        "new_pid": new.pid,
                        "restored_from_t_s": ckpt_t,
                        "message": message,
                    },
                )
            self._emit_alerts(
                self.alerts.on_worker_failed(
                    rid,
                    m.id if m else None,
                    m.row["t_s"] if m else None,
                    when,
                    m.row["margin_s"] if m else None,
                    message,
                )
            )
        self._broadcast_obstacles()

    # --- history -------------------------------------------------------------------

    async def lateness_report(
        self, robot_id: str | None, since: datetime | None, until: datetime | None
    ) -> dict[str, Any]:
        where: list[str] = ["m.status IN ('completed', 'cancelled', 'failed', 'interrupted')"]
        params: list[Any] = []
        if robot_id is not None:
            where.append("m.robot_id = ?")
            params.append(robot_id)
        if since is not None:
            where.append("m.ended_unix >= ?")
            params.append(_unix(since))
        if until is not None:
            where.append("m.ended_unix < ?")
            params.append(_unix(until))
        clause = " AND ".join(where)

        def job(conn: Any) -> tuple[list[Any], list[Any]]:
            rows = conn.execute(
                f"SELECT id, robot_id, status, lateness_s FROM missions m WHERE {clause}", params
            ).fetchall()
            causes = conn.execute(
                "SELECT m.robot_id, e.data_json FROM events e JOIN missions m "
                f"ON m.id = e.mission_id WHERE e.kind = 'obstacle_cleared' AND {clause}",
                params,
            ).fetchall()
            return rows, causes

        rows, causes = await self.store.call(job)
        per: dict[str, dict[str, Any]] = {}
        for row in rows:
            p = per.setdefault(row["robot_id"], {"ended": 0, "lateness": []})
            p["ended"] += 1
            if row["status"] == "completed":
                p["lateness"].append(row["lateness_s"] or 0.0)
        delay: dict[str, dict[str, float]] = {}
        for rid, data_json in causes:
            data = db.loads(data_json) or {}
            action = str(data.get("action", ""))
            cause = (
                "wait" if action == "wait" else "bypass" if action.startswith("bypass") else action
            )
            d = float(data.get("delay_s") or 0.0)
            bucket = delay.setdefault(rid, {"bypass": 0.0, "wait": 0.0})
            bucket[cause] = bucket.get(cause, 0.0) + d
        out = []
        for rid in sorted(per):
            lat = per[rid]["lateness"]
            late = [x for x in lat if x > ON_TIME_TOLERANCE_S]
            out.append(
                {
                    "robot_id": rid,
                    "missions": per[rid]["ended"],
                    "completed": len(lat),
                    "on_time": len(lat) - len(late),
                    "late": len(late),
                    "mean_lateness_s": (sum(lat) / len(lat)) if lat else None,
                    "p95_lateness_s": percentile(lat, 95.0) if lat else None,
                    "max_lateness_s": max(lat) if lat else None,
                    "delay_by_cause_s": delay.get(rid, {"bypass": 0.0, "wait": 0.0}),
                }
            )
        return {
            "since": None if since is None else iso_from_unix(_unix(since)),
            "until": None if until is None else iso_from_unix(_unix(until)),
            "robots": out,
        }

    def shutdown(self) -> None:
        """The process is stopping: what still runs ends `interrupted`, at its last sample."""
        for m in list(self.missions.values()):
            r = self.robots.get(m.row["robot_id"])
            if r is not None:
                r.mission_id = None
                r.queue.clear()
            m.row.update(
                status="interrupted",
                ended_at=m.row["last_seen_at"] or m.row["started_at"] or m.row["created_at"],
                ended_unix=time.time(),
                lateness_s=None,
                reason="The service was stopped before the mission ended.",
            )
            self._save_mission(m)
            self.missions.pop(m.id, None)

    def health(self) -> dict[str, Any]:
        workers = []
        for w in self.pool.workers:
            steps, late = self.worker_stats.get(w.index, (0, 0))
            workers.append(
                {
                    "index": w.index,
                    "pid": w.pid,
                    "alive": w.alive,
                    "restarts": self.pool.restarts[w.index],
                    "robots": sorted(w.robots),
                    "steps": steps,
                    "late_steps": late,
                }
            )
        return {
            "status": "ok" if all(w["alive"] for w in workers) else "degraded",
            "world_t_s": self.clock.now(),
            "speed": self.clock.speed,
            "map": self.fab_map.name,
            "robots": len(self.robots),
            "dashboard_port": None,
            "workers": workers,
        }

    # --- snapshots, health ---------------------------------------------------------

    def snapshot(
        self, robot_id: str | None = None, queued_max: int = SNAPSHOT_QUEUED_MAX
    ) -> list[Message]:
        """The snapshot message, then each robot's latest profile; bounded however long
        the queues are: every robot's current mission and at most `queued_max` queued ones
        (the next of every robot first), with `queued_total` saying how many are queued."""
        robots = [r for r in self.robots.values() if robot_id is None or r.id == robot_id]
        current = [self.missions[r.mission_id] for r in robots if r.mission_id in self.missions]
        queued: list[MissionState] = []
        queues = [r.queue for r in robots if r.queue]
        depth = 0
        while queues and len(queued) < queued_max:  # the next of every robot, then the one after
            for q in queues:
                if depth < len(q) and len(queued) < queued_max:
                    queued.append(self.missions[q[depth]])
            depth += 1
            queues = [q for q in queues if len(q) > depth]
        msgs: list[Message] = [
            {
                "type": "snapshot",
                "robots": [self._robot_public(r) for r in robots],
                "missions": [
                    shown
                    for shown in (try_mission_public(m.row, m.legs) for m in current + queued)
                    if shown is not None
                ],
                "queued_total": sum(len(r.queue) for r in robots),
                "obstacles": self.obstacles_public(),
                "map": jsonable(self.fab_map.to_dict()),
            }
        ]
        msgs += [r.profile for r in robots if r.profile is not None]
        return msgs


_FIELD_PART = re.compile(r"([A-Za-z_]+)(?:\[(\d+)\])?")


def field_loc(where: str) -> tuple[str | int, ...]:
    """'waypoints[1].duration_s' -> ('body', 'waypoints', 1, 'duration_s')."""
    loc: list[str | int] = ["body"]
    for part in where.split("."):
        match = _FIELD_PART.fullmatch(part)
        if match is None:
            loc.append(part)
            continue
        loc.append(match.group(1))
        if match.group(2) is not None:
            loc.append(int(match.group(2)))
    return tuple(loc)


def _problem_error(p: Any) -> dict[str, Any]:
    ctx: dict[str, Any] = {}
    if p.index is not None:
        ctx["leg"] = p.index
    if p.t_min_s is not None:
        ctx["t_min_s"] = round(float(p.t_min_s), 2)
    kind = "infeasible_leg" if p.t_min_s is not None else "invalid_plan"
    return field_error(field_loc(p.field or "waypoints"), p.message, p.duration_s, kind, **ctx)


def _plan_problems(exc: Any, body: MissionCreate) -> list[dict[str, Any]]:
    out = []
    for p in getattr(exc, "problems", None) or []:
        out.append(_problem_error(p))
    if not out:
        out.append(field_error(("body", "waypoints"), str(exc), None, "invalid_plan"))
    return out


def _leg_rows(mission_id: str, plan: Any) -> list[dict[str, Any]]:
    rows = []
    for leg in plan.legs:
        rows.append(
            {
                "mission_id": mission_id,
                "idx": leg.index,
                "start_json": db.dumps(
                    {"x": leg.start.x, "y": leg.start.y, "theta": leg.start.theta}
                ),
                "end_json": db.dumps({"x": leg.end.x, "y": leg.end.y, "theta": leg.end.theta}),
                "duration_s": leg.duration_s,
                "distance_m": leg.distance_m,
                "t_min_s": leg.t_min_s,
                "t_min_max_s": leg.t_min_max_s,
                "planned_start_s": leg.planned_start_s,
                "planned_end_s": leg.planned_end_s,
                "actual_end_s": None,
                "lateness_s": None,
            }
        )
    return rows


def _unix(dt: datetime) -> float:
    """Unix seconds; a time without a zone is taken as UTC, the zone of the whole API."""
    if dt.tzinfo is None:
        dt = dt.replace(tzinfo=UTC)
    return dt.timestamp()


def encode_cursor(seq: int) -> str:
    return base64.urlsafe_b64encode(f"seq:{seq}".encode()).decode().rstrip("=")


def decode_cursor(cursor: str) -> int:
    try:
        text = base64.urlsafe_b64decode(cursor + "=" * (-len(cursor) % 4)).decode()
        if not text.startswith("seq:"):
            raise ValueError
        seq = int(text[4:])
        if not 0 <= seq <= MAX_CURSOR_SEQ:
            raise ValueError
        return seq
    except (ValueError, UnicodeDecodeError):
        raise Invalid(
            [
                field_error(
                    ("query", "cursor"),
                    "cursor is not one this service gave out: pass next_cursor from the "
                    "previous page unchanged.",
                    cursor,
                )
            ]
        ) from None


def outside_map_error(
    fab_map: Any, loc: tuple[str | int, ...], x: float, y: float, value: Any
) -> dict[str, Any] | None:
    """A 422 error for a point outside the map's bounds, naming them; None if inside."""
    xmin, ymin, xmax, ymax = fab_map.bounds
    if xmin <= x <= xmax and ymin <= y <= ymax:
        return None
    return field_error(
        loc,
        f"({x:g}, {y:g}) is outside the map {fab_map.name!r}, whose bounds "
        f"are x in [{xmin:g}, {xmax:g}] m and y in [{ymin:g}, {ymax:g}] m.",
        value,
        "outside_map",
    )


def robot_in_the_way(
    robots: Iterable[RobotState], pose: tuple[float, float, float]
) -> RobotState | None:
    """A robot whose centre is within ROBOT_CLEARANCE_M of `pose`, if any."""
    for r in robots:
        if math.hypot(r.pose[0] - pose[0], r.pose[1] - pose[1]) < ROBOT_CLEARANCE_M:
            return r
    return None


def queue_horizon_error(end_unix: float, now_unix: float) -> dict[str, Any] | None:
    """A 422 error when a mission would end (wall time, after its robot's queue) past the
    queue horizon; None when it ends within it."""
    ahead_days = (end_unix - now_unix) / 86400.0
    if ahead_days <= QUEUE_HORIZON_DAYS:
        return None
    return field_error(
        ("body", "waypoints"),
        f"the mission would end {ahead_days:.0f} days from now, after its robot's queue "
        f"and at this world speed; a robot's queue must end within {QUEUE_HORIZON_DAYS} "
        "days: shorten the legs, or wait for the queue to shorten.",
        None,
        "queue_too_long",
    )


def percentile(values: list[float], q: float) -> float:
    """The q-th percentile, linear between closest ranks (numpy's default)."""
    xs = sorted(values)
    pos = (len(xs) - 1) * q / 100.0
    lo = math.floor(pos)
    hi = min(lo + 1, len(xs) - 1)
    return xs[lo] + (xs[hi] - xs[lo]) * (pos - lo)


async def sleep_ticks(fleet: Fleet, period_s: float) -> None:
    while True:
        await asyncio.sleep(period_s)
        try:
            fleet.tick()
        except Exception:
            log.exception("The fleet's housekeeping failed.")
