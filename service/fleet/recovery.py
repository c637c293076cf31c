"""A worker died and was restarted: its robots resume from their checkpoints, and say so."""

from __future__ import annotations

from service.alerts import AlertEngine
from service.fleet.ingest import Ingest
from service.fleet.missions import MissionBook
from service.fleet.obstacles import Obstacles
from service.fleet.publish import Publisher
from service.fleet.robots import Robots
from service.workers.backend import WorkerBackend, WorkerRestart


class Recovery:
    def __init__(
        self,
        backend: WorkerBackend,
        publish: Publisher,
        alerts: AlertEngine,
        robots: Robots,
        missions: MissionBook,
        obstacles: Obstacles,
        ingest: Ingest,
    ) -> None:
        self.backend = backend
        self.publish = publish
        self.alerts = alerts
        self.robots = robots
        self.missions = missions
        self.obstacles = obstacles
        self.ingest = ingest

    def on_worker_restarted(self, restart: WorkerRestart) -> None:
        """Send the new worker the whole state first (obstacles and tombstones), then
        each of its robots from its checkpoint; record the fault on each mission."""
        self.backend.change_obstacles(self.obstacles.whole_state())
        for rid in restart.robots:
            r = self.robots.by_id.get(rid)
            if r is None:
                continue
            r.replay_until = r.high_k
            m = self.missions.live.get(r.mission_id) if r.mission_id else None
            running = m is not None and not m.starting
            if r.ckpt is not None:
                self.backend.restore_robot(rid, r.ckpt, m.id if m and running else None)
            else:
                self.backend.reset_robot(rid, r.pose)
            if not running:
                self.backend.cancel_mission(rid, None)  # a checkpoint may predate a cancel
            if m is not None and m.starting:
                start = self.missions.timetable.start_of(r, m)
                self.backend.start_mission(rid, m.id, m.spec, m.plan, m.deadline_world, start)
            ckpt_t = None
            if m is not None and m.started_world is not None and r.ckpt is not None:
                ckpt_t = max(0.0, r.ckpt.world_t_s - m.started_world)
            t_s = m.record.t_s if m else None
            when = self.ingest.mission_time(m, t_s)
            how = "" if restart.exitcode is None else f" (exit code {restart.exitcode})"
            as_pid = "" if restart.new_pid is None else f" as pid {restart.new_pid}"
            message = (
                f"Worker {restart.index} (pid {restart.old_pid}) running robot {rid} died"
                f"{how}; it was restarted{as_pid}"
                + (
                    f" and mission {m.id} goes on from its checkpoint at t = {ckpt_t:.1f} s."
                    if m is not None and ckpt_t is not None
                    else "."
                )
            )
            if m is not None:
                self.publish.event(
                    rid,
                    m.id,
                    t_s,
                    when,
                    "worker_failed",
                    {
                        "worker": restart.index,
                        "pid": restart.old_pid,
                        "exitcode": restart.exitcode,
                        "new_pid": restart.new_pid,
                        "restored_from_t_s": ckpt_t,
                        "message": message,
                    },
                )
            self.publish.alerts(
                self.alerts.on_worker_failed(
                    rid, m.id if m else None, t_s, when, m.record.margin_s if m else None, message
                )
            )
