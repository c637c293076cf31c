"""The dashboard's state-keeping: stream messages in, the latest state per robot out."""

from __future__ import annotations

import math
from datetime import UTC, datetime
from typing import Any

import numpy as np
import pytest

from cli.benchmarks.dashboard import SyntheticFleet
from service.messages import AlertMsg, EventMsg, MissionMsg, ObstacleMsg
from service.schemas import ENDED_STATUSES
from sim.types import Rect
from tests.web.messages import (
    alert,
    mission,
    mission_msg,
    obstacle,
    pose,
    profile,
    snapshot,
    traffic,
    yield_out,
)
from web.lateness import LatenessSummary
from web.mapview import MapView
from web.state import FleetState, path_from_mission
from web.track import StateLimits, robot_status


@pytest.mark.parametrize(
    ("mode", "margin", "status"),
    [
        ("following", 2.0, "on_plan"),
        ("following", 0.0, "on_plan"),
        ("recovering", 1.0, "catching_up"),
        ("waiting", 1.0, "held"),
        ("stopping", 1.0, "held"),
        ("bypassing", 1.0, "held"),
        ("following", -0.1, "late"),
        ("bypassing", -3.0, "late"),
        ("idle", None, "idle"),
        ("done", 5.0, "idle"),
    ],
)
def test_status_from_mode_and_margin(mode: str, margin: float | None, status: str) -> None:
    assert robot_status(mode, margin) == status


def test_map_from_rects_and_from_dict_agree() -> None:
    rects = (Rect(3.0, 4.0, 2.0, 1.0, 0.3, "equipment", "etch-1"), Rect(0, 5, 0.2, 10, kind="wall"))

    class FabMap:
        name = "bay"
        bounds = (0.0, 0.0, 20.0, 10.0)
        fixtures = rects

    d = {
        "name": "bay",
        "bounds": [0, 0, 20, 10],
        "fixtures": [
            {"cx": r.cx, "cy": r.cy, "length_m": r.length_m, "width_m": r.width_m,
             "yaw": r.yaw, "kind": r.kind, "name": r.name}
            for r in rects
        ],
    }  # fmt: skip
    assert MapView.from_map(FabMap()) == MapView.from_dict(d)


def test_pose_keeps_the_latest_state_per_robot() -> None:
    state = FleetState()
    state.apply(pose("r1", x=1.0, t=1.0))
    state.apply(pose("r2", x=7.0, t=1.0, mode="waiting", margin_s=-2.0, lateness_s=2.0))
    state.apply(pose("r1", x=1.5, t=1.1, mode="recovering"))
    assert state.robot_ids() == ["r1", "r2"]
    r1, r2 = state.robots["r1"], state.robots["r2"]
    assert (r1.x, r1.mode, r1.status) == (1.5, "recovering", "catching_up")
    assert (r2.margin_s, r2.lateness_s, r2.status) == (-2.0, 2.0, "late")
    assert r1.hist_t_s == [1.0, 1.1]
    assert r1.pose_version == 2


def test_robot_ids_sort_naturally() -> None:
    state = FleetState()
    for r in ("r10", "r2", "r1"):
        state.apply(pose(r))
    assert state.robot_ids() == ["r1", "r2", "r10"]


def test_trail_grows_by_distance_and_by_status_change() -> None:
    state = FleetState()
    state.apply(pose(x=0.0, y=0.0, t=0.0))
    state.apply(pose(x=0.01, y=0.0, t=0.1))  # too close: no new trail point
    state.apply(pose(x=0.2, y=0.0, t=0.2))
    state.apply(pose(x=0.21, y=0.0, t=0.3, mode="bypassing"))  # close, but the status changed
    track = state.robots["r1"]
    assert track.trail_x == [0.0, 0.2, 0.21]
    assert track.trail_status == ["on_plan", "on_plan", "held"]


def test_long_trail_is_thinned_and_still_ends_under_the_robot() -> None:
    state = FleetState(limits=StateLimits(trail_max_points=10, history_max_samples=10))
    for k in range(25):
        state.apply(pose(x=float(k), t=float(k)))
    track = state.robots["r1"]
    assert len(track.trail_x) <= 10
    assert track.trail_x[-1] == 24.0
    assert len(track.hist_t_s) <= 10
    assert track.hist_t_s == sorted(track.hist_t_s)


def test_out_of_order_pose_moves_the_robot_but_not_the_plots() -> None:
    state = FleetState()
    state.apply(pose(t=2.0, x=2.0))
    state.apply(pose(t=1.0, x=1.0))
    track = state.robots["r1"]
    assert track.x == 1.0
    assert track.hist_t_s == [2.0]


def test_mission_gives_the_planned_path() -> None:
    state = FleetState()
    state.apply(mission_msg())
    track = state.robots["r1"]
    assert track.mission_id == "m1"
    np.testing.assert_allclose(track.path_xy, [[0, 0], [5, 0], [5, 4]])
    assert path_from_mission(mission()).shape == (3, 2)


def test_new_mission_resets_trail_plots_and_profiles() -> None:
    state = FleetState()
    state.apply(mission_msg())
    state.apply(pose(t=1.0))
    state.apply(profile("planned", [0, 5, 10], [0, 1, 0], mission="m1"))
    assert state.robots["r1"].planned
    state.apply(pose(mission="m2", t=0.5, x=9.0))
    track = state.robots["r1"]
    assert track.mission_id == "m2"
    assert track.planned == [] and track.hist_t_s == [0.5] and track.trail_x == [9.0]
    assert track.path_xy.shape == (0, 2)


def test_late_news_of_a_previous_mission_does_not_undo_the_new_one() -> None:
    state = FleetState()
    state.apply(pose(mission="m1", t=50.0))
    state.apply(profile("planned", [0, 5, 10], [0, 1, 0], mission="m2"))
    state.apply(pose(mission="m1", t=50.1, x=5.0, mode="done"))  # sent before m2 started
    track = state.robots["r1"]
    assert track.mission_id == "m2" and track.planned and track.x == 1.0


def test_mission_queued_behind_a_running_one_waits_for_its_first_pose() -> None:
    state = FleetState()
    state.apply(mission_msg())
    state.apply(pose(mission="m1", t=1.0))
    state.apply(mission_msg(id="m2", status="queued"))
    assert state.robots["r1"].mission_id == "m1"
    state.apply(mission_msg(status="completed"))
    state.apply(mission_msg(id="m3", status="queued"))
    assert state.robots["r1"].mission_id == "m3"  # nothing runs: the next one shows


@pytest.mark.parametrize("ended", sorted(ENDED_STATUSES))
def test_every_status_the_service_ends_a_mission_with_frees_the_robot(ended: str) -> None:
    state = FleetState()
    state.apply(mission_msg())
    state.apply(pose(mission="m1", t=1.0))
    state.apply(mission_msg(status=ended))
    state.apply(mission_msg(id="m2", status="queued"))
    assert state.robots["r1"].mission_id == "m2"


def test_finished_mission_does_not_take_over_the_robot() -> None:
    state = FleetState()
    state.apply(mission_msg())
    state.apply(mission_msg(id="m0", status="completed"))
    assert state.robots["r1"].mission_id == "m1"


@pytest.mark.parametrize("status", sorted(ENDED_STATUSES))
def test_after_any_end_the_service_sends_the_next_mission_takes_over(status: str) -> None:
    state = FleetState()
    state.apply(mission_msg())
    state.apply(mission_msg(status=status))
    state.apply(mission_msg(id="m2", status="queued"))
    assert state.robots["r1"].mission_id == "m2"


def test_profiles_planned_per_leg_extend_and_a_new_plan_replaces() -> None:
    state = FleetState()

    state.apply(profile("planned", [0, 5, 10], [0, 1, 0]))
    state.apply(profile("planned", [10, 14, 18], [0, 1, 0]))
    assert [p.t_s[0] for p in state.robots["r1"].planned] == [0, 10]
    state.apply(profile("reconfigured", [12, 13, 16], [0, 1.5, 0]))
    assert len(state.robots["r1"].reconfigured) == 1
    state.apply(profile("planned", [0, 9, 18], [0, 1, 0]))
    assert [p.t_s[-1] for p in state.robots["r1"].planned] == [18]


def test_malformed_profile_is_ignored() -> None:
    state = FleetState()
    state.apply(profile("planned", [0, 1], [0]))
    assert state.robots["r1"].planned == []
    assert state.ignored == 1


def test_obstacles_appear_and_leave() -> None:
    state = FleetState()
    ob = obstacle("o1")
    assert state.obstacles_since(-1) == (state.obstacles_version, {})
    state.apply(ObstacleMsg(event="added", obstacle=ob))
    assert list(state.obstacles) == ["o1"]
    v = state.obstacles_version
    assert state.obstacles_since(v - 1) == (v, {"o1": ob})
    assert state.obstacles_since(v) is None  # nothing new to draw
    state.apply(ObstacleMsg(event="removed", obstacle=ob))
    assert state.obstacles == {} and state.obstacles_version == v + 1
    state.apply(ObstacleMsg(event="removed", obstacle=ob))  # already gone
    assert state.obstacles_version == v + 1


def test_alerts_are_numbered_and_kept() -> None:
    state = FleetState()
    for kind in ("margin_negative", "margin_recovered", "mission_late"):
        state.apply(alert(kind))
    assert [a.type for _, a in state.alerts_after(1)] == ["margin_recovered", "mission_late"]
    assert state.alerts_seq == 3


def test_an_event_changes_nothing_shown() -> None:
    state = FleetState()
    state.apply(pose())
    versions = (state.roster_version, state.robots["r1"].pose_version, state.schedule_version)
    state.apply(
        EventMsg(robot_id="r1", mission_id="m1", t_s=1.0, time="", kind="replanned", data={})
    )
    assert versions == (
        state.roster_version,
        state.robots["r1"].pose_version,
        state.schedule_version,
    )
    assert state.ignored == 0


def test_nan_and_null_fields_read_as_unknown() -> None:
    state = FleetState()
    state.apply(pose(margin_s=None, speed_mps=math.nan, leg=None))
    track = state.robots["r1"]
    assert track.margin_s is None and track.speed_mps is None and track.leg is None
    assert math.isnan(track.hist_speed_mps[-1])


def test_snapshot_sets_map_robots_missions_obstacles() -> None:
    fleet = SyntheticFleet(5)
    state = FleetState()
    state.apply(pose("ghost"))
    state.apply(fleet.snapshot())
    assert state.robot_ids() == ["r1", "r2", "r3", "r4", "r5"]
    assert state.map is not None and state.map.name == "synthetic"
    assert len(state.map.fixtures) == len(fleet.map.fixtures)
    assert state.robots["r3"].mission_id == "m3"
    assert state.robots["r3"].path_xy.shape == (5, 2)


def test_snapshot_keeps_what_was_learnt_of_the_same_mission() -> None:
    fleet = SyntheticFleet(2)
    state = FleetState()
    for msg in fleet.start():
        state.apply(msg)
    for _ in range(20):
        for msg in fleet.tick(0.1):
            state.apply(msg)
    before = list(state.robots["r1"].hist_t_s)
    version = state.robots["r1"].trail_version
    state.apply(fleet.snapshot())
    assert state.robots["r1"].hist_t_s == before
    assert state.robots["r1"].planned
    assert state.robots["r1"].trail_version >= version


def test_synthetic_fleet_drives_every_message_type() -> None:
    fleet = SyntheticFleet(6)
    state = FleetState()
    kinds: set[str] = set()
    for msg in fleet.start():
        kinds.add(type(msg).__name__)
        state.apply(msg)
    for _ in range(250):
        for msg in fleet.tick(0.1):
            kinds.add(msg.type if isinstance(msg, AlertMsg) else type(msg).__name__)
            state.apply(msg)
    assert {"SnapshotMsg", "ProfileMsg", "PoseMsg", "ObstacleMsg", "EventMsg"} <= kinds
    assert "margin_negative" in kinds
    assert state.ignored == 0
    assert state.robots["r2"].reconfigured


def _mission_msg(mid: str, status: str, robot: str = "r1", **kw: Any) -> MissionMsg:
    return mission_msg(id=mid, robot_id=robot, status=status, **kw)


def test_live_missions_follow_the_lifecycle_and_the_snapshot() -> None:
    state = FleetState()
    state.apply(_mission_msg("A", "running", predicted_end_at="2026-03-01T10:01:00Z"))
    state.apply(_mission_msg("B", "queued", due_at="2026-03-01T10:05:00+00:00"))
    version = state.schedule_version
    assert {r: sorted(m.id for m in ms) for r, ms in state.live_missions().items()} == {
        "r1": ["A", "B"]
    }
    assert state.live_missions()["r1"][1].due_at == "2026-03-01T10:05:00+00:00"
    state.apply(_mission_msg("A", "completed", ended_at="2026-03-01T10:01:02Z"))
    assert state.schedule_version > version
    assert [m.id for m in state.live_missions()["r1"]] == ["B"]
    state.apply(_mission_msg("B", "cancelled", ended_at="2026-03-01T10:02:00Z"))
    assert state.live_missions() == {}
    state.apply(snapshot(missions=[mission(id="C", status="queued")]))
    assert [m.id for m in state.live_missions()["r1"]] == ["C"]


def test_ended_missions_are_counted_once_and_by_the_on_time_rule_of_the_history() -> None:
    state = FleetState()
    t = "2026-03-01T10:0{}:00Z"
    for i, (status, late) in enumerate(
        [("completed", 0.0), ("completed", 0.1), ("completed", 8.0), ("failed", 30.0)]
    ):
        for _ in range(2):  # a repeat of an end is not a second end
            state.apply(_mission_msg(f"m{i}", status, ended_at=t.format(i), lateness_s=late))
    state.apply(_mission_msg("old", "completed", ended_at="2026-02-27T10:00:00Z", lateness_s=50))
    since = datetime(2026, 2, 28, 10, 0, tzinfo=UTC)
    summary = LatenessSummary.from_ended(list(state.ended), since)
    assert (summary.completed, summary.on_time, summary.source) == (3, 2, "seen")
    assert summary.mean_lateness_s == pytest.approx(8.1 / 3)
    assert summary.on_time_pct == pytest.approx(200 / 3)


def test_the_lateness_report_is_read_as_it_is_today_and_when_it_grows() -> None:
    today = {
        "since": None, "until": None,
        "robots": [
            {"robot_id": "a", "missions": 3, "completed": 2, "on_time": 1, "late": 1,
             "mean_lateness_s": 9.0, "p95_lateness_s": 17.1, "max_lateness_s": 18.0,
             "delay_by_cause_s": {"bypass": 3.0, "wait": 20.0}},
            {"robot_id": "b", "missions": 1, "completed": 1, "on_time": 1, "late": 0,
             "mean_lateness_s": 0.0, "p95_lateness_s": 0.0, "max_lateness_s": 0.0,
             "delay_by_cause_s": {}},
            {"robot_id": "c", "missions": 1, "completed": 0, "on_time": 0, "late": 0,
             "mean_lateness_s": None, "p95_lateness_s": None, "max_lateness_s": None,
             "delay_by_cause_s": {}},
        ],
    }  # fmt: skip
    s = LatenessSummary.from_report(today)
    assert s is not None and (s.completed, s.on_time, s.source) == (3, 2, "history")
    assert s.mean_lateness_s == pytest.approx(6.0)
    grown = {
        **today,
        "by_cause": [{"cause": "obstacle:o1", "lateness_s": 3.0}],
        "by_zone": {"litho": 1.0},
        "robots": [{**r, "by_cause": {}} for r in today["robots"]],
    }
    assert LatenessSummary.from_report(grown) == s
    assert LatenessSummary.from_report({"detail": "nope"}) is None
    assert LatenessSummary.from_report([1, 2]) is None
    empty = LatenessSummary.from_report({"robots": []})
    assert empty is not None and empty.on_time_pct is None and empty.mean_lateness_s is None


def test_traffic_messages_and_the_snapshot_give_the_yields_in_force() -> None:
    state = FleetState()
    y = yield_out("a", "b")
    state.apply(traffic([y]))
    assert state.yields == [y] and state.yields_version == 1
    state.apply(traffic([yield_out("a", "b")]))  # a repeat changes nothing
    assert state.yields_version == 1
    state.apply(snapshot())
    assert state.yields == [] and state.yields_version == 2


def test_traffic_messages_and_the_snapshot_give_the_reserved_stretches() -> None:
    state = FleetState()
    held = ("a", [(50.0, 50.0), (90.0, 0.0)])
    bad = ("b", [(1.0, math.nan)])  # no finite point: not shown
    state.apply(traffic(reservations=[held, bad]))
    assert state.reservations == {"a": [(50.0, 50.0), (90.0, 0.0)]}
    state.apply(snapshot())  # a snapshot without reservations: none shown
    assert state.reservations == {}
