"""The obstacle model kept in the history: a start reads its sums instead of learning every
mission again, and answers as the whole history learned at once; the migration that adds it
to a history written before it; the retention leaves what was learned learned."""

from __future__ import annotations

import json
import math
import random
import sqlite3
from pathlib import Path
from typing import Any

import pytest

from cli.benchmarks.history_scale import build
from service.clock import iso_from_unix
from service.fleet.zonehistory import ZoneHistory
from service.store import details, history, learned
from service.store.db import MIGRATIONS, SCHEMA_VERSION, connect
from service.store.learned import Lesson, ZoneSums
from service.store.records import CompletedRoute
from service.workers.sim import REAL_SIM
from tests.service.inprocess import InProcessService
from tests.service.test_forecast import LONG_WAIT, UPPER, add_robot, leg_to, run_to_end

NOW = 1_800_000_000.0  # [s] Unix: the generated history ends here
FAB_MAP = REAL_SIM.load_map("paper")


@pytest.fixture(scope="module")
def generated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Some hundreds of completed missions of 4 robots over half a day, with their obstacle
    events, as the service stores them."""
    path = tmp_path_factory.mktemp("learned") / "h.db"
    build(path, robots=4, days=0.5, seed=5, now_unix=NOW, full_hours=0.25)
    return path


def _copy(generated: Path, tmp_path: Path) -> Path:
    """A copy of the generated history where `InProcessService(tmp_path)` opens it."""
    path = tmp_path / "ontime.db"
    src, dst = sqlite3.connect(generated), sqlite3.connect(path)
    src.backup(dst)
    src.close()
    dst.close()
    return path


def _routes(path: Path) -> list[CompletedRoute]:
    """Every completed mission the file keeps, as the model learns from it."""
    conn = connect(path)
    try:
        return history.completed_routes(conn)
    finally:
        conn.close()


def _learned_at_once(path: Path) -> ZoneHistory:
    """The model of every completed mission the file keeps, learned at once."""
    zones = ZoneHistory(FAB_MAP)
    zones.learn(_routes(path))
    return zones


def _model(zones: ZoneHistory) -> list[Any]:
    """Every zone's history and posterior, and the fitted prior: equal to the last bit."""
    m = zones.model
    return [m.prior] + [
        (z.zone.id, z.metres, z.obstacles, z.blockings, z.longer, z.prior_rate_per_m, z.rate_per_m)
        for z in m.all()
    ]


def _answers(svc: InProcessService) -> tuple[bytes, bytes]:
    """GET /history/obstacles and the forecast of a dry run of robot h along the aisle's
    upper half and back, as sent."""
    shown = svc.http.get("/history/obstacles")
    assert shown.status_code == 200, shown.text
    pose = svc.http.get("/robots/h").json()["pose"]
    here, there = sorted(UPPER, key=lambda p: math.hypot(p[0] - pose["x"], p[1] - pose["y"]))
    body = {"robot_id": "h", "waypoints": [leg_to(*there), leg_to(*here)]}
    dry = svc.http.post("/missions", params={"dry_run": "true"}, json=body)
    assert dry.status_code == 200, dry.text
    return shown.content, json.dumps(dry.json()["forecast"]).encode()


def _count_lessons(monkeypatch: pytest.MonkeyPatch) -> list[str | None]:
    """The missions the service learns from their events from now on."""
    seen: list[str | None] = []
    lesson_of = ZoneHistory.lesson_of

    def counted(self: ZoneHistory, route: CompletedRoute) -> Lesson:
        seen.append(route.mission_id)
        return lesson_of(self, route)

    monkeypatch.setattr(ZoneHistory, "lesson_of", counted)
    return seen


def _unmarked(path: Path) -> int:
    with sqlite3.connect(path) as conn:
        n: int = conn.execute(
            "SELECT COUNT(*) FROM missions WHERE status = 'completed' AND model_learned IS NULL"
        ).fetchone()[0]
    return n


def test_an_exact_sum_is_the_same_in_any_order() -> None:
    rng = random.Random(3)
    values = [rng.uniform(0, 1) * 10 ** rng.randint(-12, 6) for _ in range(2000)]
    sums = set()
    for _ in range(5):
        rng.shuffle(values)
        partials: list[float] = []
        for v in values:
            learned.add_exact(partials, v)
        sums.add(math.fsum(partials))
    assert sums == {math.fsum(values)}
    assert math.fsum(values) != sum(values)  # the naive sum would differ: the test can fail


def test_the_model_depends_on_the_missions_learned_not_their_order(generated: Path) -> None:
    routes = _routes(generated)
    assert len(routes) > 300
    forward, backward = ZoneHistory(FAB_MAP), ZoneHistory(FAB_MAP)
    forward.learn(routes)
    backward.learn(reversed(routes))
    assert _model(forward) == _model(backward)
    assert forward.public().model_dump_json() == backward.public().model_dump_json()


def test_the_stored_sums_are_those_learned_and_a_mission_counts_once(
    generated: Path, tmp_path: Path
) -> None:
    path = _copy(generated, tmp_path)
    conn = connect(path)
    try:
        routes = history.completed_routes(conn)
        zones = ZoneHistory(FAB_MAP)
        lessons = zones.learn(routes)
        learned.reset(conn, zones.key)
        assert learned.record(conn, lessons[:100]) == 100
        assert learned.compact(conn) > 0  # their times packed, the next ones recorded loose
        assert learned.record(conn, lessons) == len(lessons) - 100  # the first 100 kept once
        assert learned.record(conn, lessons[50:60]) == 0
        stored = learned.load(conn, zones.key)
        assert stored == zones._sums
        learned.compact(conn)
        assert conn.execute("SELECT COUNT(*) FROM model_blockings").fetchone()[0] == 0
        assert learned.load(conn, zones.key) == stored
        assert stored is not None and stored.missions == len(routes)
        assert any(stored.blockings.values()) and any(stored.longer.values())
        assert learned.load(conn, zones.key + " (another map)") is None
        assert learned.unlearned(conn).last_seq is None  # every completed mission is marked
    finally:
        conn.close()


def test_a_restart_reads_the_stored_model_and_answers_as_the_history_learned_at_once(
    generated: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The first start learns the history and keeps it; a mission completed live adds its
    lesson; the next start learns no mission, yet its model, GET /history/obstacles and a
    forecast are those of a start that learned every mission again."""
    path = _copy(generated, tmp_path)
    svc = InProcessService(tmp_path)
    try:
        add_robot(svc, "h", *UPPER[0])
        done = run_to_end(
            svc, {"robot_id": "h", "waypoints": [leg_to(*UPPER[1])], "disturbances": [LONG_WAIT]}
        )
        assert done["status"] == "completed"
        assert any(e["kind"] == "obstacle_cleared" for e in done["events"])
        live_missions = svc.fleet.zones.missions
    finally:
        svc.close()
    assert _unmarked(path) == 0

    lessons = _count_lessons(monkeypatch)
    again = InProcessService(tmp_path)
    try:
        restarted = _answers(again)
        assert again.fleet.zones.missions == live_missions
        restarted_model = _model(again.fleet.zones)
    finally:
        again.close()
    assert lessons == []  # nothing learned from the missions' events

    with sqlite3.connect(path) as conn:
        conn.execute("DELETE FROM model_state")  # the stored model gone: learned again
    anew = InProcessService(tmp_path)
    try:
        relearned = _answers(anew)
        relearned_model = _model(anew.fleet.zones)
    finally:
        anew.close()
    assert len(lessons) == live_missions
    assert relearned == restarted
    assert relearned_model == restarted_model == _model(_learned_at_once(path))
    assert json.loads(restarted[0]) == json.loads(_learned_at_once(path).public().model_dump_json())
    seen = next(e["data"] for e in done["events"] if e["kind"] == "obstacle_detected")
    where = ZoneHistory(FAB_MAP).grid.zone_at(seen["x"], seen["y"])

    def waits(shown: dict[str, Any]) -> int:
        return int(next(z["waits"] for z in shown["zones"] if z["id"] == where))

    generated_only = json.loads(_learned_at_once(generated).public().model_dump_json())
    assert waits(json.loads(restarted[0])) == waits(generated_only) + 1  # the live mission's


def test_a_start_learns_only_the_completed_missions_not_in_the_stored_model(
    generated: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Missions completed but not recorded (the process stopped between the two writes)
    are learned at the next start, and only they."""
    path = _copy(generated, tmp_path)
    with sqlite3.connect(path) as conn:
        held = [
            r[0]
            for r in conn.execute(
                "SELECT id FROM missions WHERE status = 'completed' ORDER BY seq LIMIT 25 OFFSET 40"
            )
        ]
        conn.executemany("UPDATE missions SET status = 'failed' WHERE id = ?", [(m,) for m in held])
    InProcessService(tmp_path).close()
    with sqlite3.connect(path) as conn:  # completed, and not in the stored model
        conn.executemany(
            "UPDATE missions SET status = 'completed' WHERE id = ?", [(m,) for m in held]
        )
    assert _unmarked(path) == 25
    lessons = _count_lessons(monkeypatch)
    svc = InProcessService(tmp_path)
    try:
        model = _model(svc.fleet.zones)
        shown = svc.http.get("/history/obstacles").json()
    finally:
        svc.close()
    assert sorted(m for m in lessons if m is not None) == sorted(held)
    assert _unmarked(path) == 0
    at_once = _learned_at_once(path)
    assert model == _model(at_once)
    assert shown == json.loads(at_once.public().model_dump_json())


# the version before the stored model (its migration's index)
BEFORE_STORED_MODEL = next(
    i for i, m in enumerate(MIGRATIONS) if isinstance(m, str) and "CREATE TABLE model_state" in m
)


def _before_the_stored_model(path: Path) -> None:
    """The file as the schema before the stored model left it (and what came after it)."""
    with sqlite3.connect(path) as conn:
        conn.execute("DROP INDEX missions_unlearned")
        conn.execute("ALTER TABLE missions DROP COLUMN model_learned")
        for table in ("model_state", "model_zones", "model_blockings", "model_blocking_packs"):
            conn.execute(f"DROP TABLE {table}")
        for column in ("manufacturer", "serial_number"):  # a robot's VDA 5050 names
            conn.execute(f"ALTER TABLE robots DROP COLUMN {column}")
        conn.execute(f"PRAGMA user_version = {BEFORE_STORED_MODEL}")


def test_a_history_from_before_the_stored_model_is_learned_once_at_its_first_start(
    generated: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = _copy(generated, tmp_path)
    _before_the_stored_model(path)
    assert str(MIGRATIONS[BEFORE_STORED_MODEL]).count("CREATE TABLE") == 4
    with sqlite3.connect(path) as conn:
        completed = conn.execute("SELECT COUNT(*) FROM missions WHERE status = 'completed'")
        n = completed.fetchone()[0]
        assert not conn.execute("SELECT 1 FROM sqlite_schema WHERE name = 'model_zones'").fetchall()
    connect(path).close()  # the migration
    with sqlite3.connect(path) as conn:
        assert conn.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    assert _unmarked(path) == n
    lessons = _count_lessons(monkeypatch)
    first = InProcessService(tmp_path)
    try:
        shown = first.http.get("/history/obstacles").content
    finally:
        first.close()
    assert len(lessons) == n and _unmarked(path) == 0
    second = InProcessService(tmp_path)
    try:
        assert second.http.get("/history/obstacles").content == shown
    finally:
        second.close()
    assert len(lessons) == n  # the second start learned none
    with sqlite3.connect(path) as conn:
        assert conn.execute("SELECT missions FROM model_state").fetchone()[0] == n
    assert json.loads(shown) == json.loads(_learned_at_once(path).public().model_dump_json())


def test_missions_deleted_by_the_retention_stay_learned(generated: Path, tmp_path: Path) -> None:
    """As in the service that learned them: the retention deletes rows, not lessons."""
    path = _copy(generated, tmp_path)
    svc = InProcessService(tmp_path)
    try:
        add_robot(svc, "h", *UPPER[0])
        before = _answers(svc)
        learned_from = svc.fleet.zones.missions
    finally:
        svc.close()
    conn = connect(path)
    try:
        cutoff = NOW - 0.25 * 86400.0
        while history.prune(conn, cutoff, iso_from_unix(cutoff), 500):
            pass
        left = conn.execute("SELECT COUNT(*) FROM missions WHERE status = 'completed'")
        assert 0 < left.fetchone()[0] < learned_from * 0.7
        # and every trace and restating event deleted (--history-detail-days)
        while not details.thin_step(conn, NOW + 1.0).done:
            pass
        assert conn.execute("SELECT COUNT(*) FROM telemetry").fetchone()[0] == 0
    finally:
        conn.close()
    again = InProcessService(tmp_path)
    try:
        assert _answers(again) == before
        assert again.fleet.zones.missions == learned_from
    finally:
        again.close()
    kept = _learned_at_once(path).public().model_dump_json()
    assert json.loads(kept) != json.loads(before[0])  # learning what is left would differ


@pytest.mark.parametrize(
    "corrupt",
    [
        "UPDATE model_zones SET metres_json = 'not json' WHERE zone = "
        "(SELECT MIN(zone) FROM model_zones)",
        "UPDATE model_zones SET metres_json = '[NaN]'",
        "UPDATE model_blocking_packs SET times = x'0102'",
    ],
)
def test_stored_sums_that_cannot_be_read_are_learned_again(
    generated: Path, tmp_path: Path, corrupt: str
) -> None:
    path = _copy(generated, tmp_path)
    InProcessService(tmp_path).close()  # learned, recorded, and its times packed at the next
    InProcessService(tmp_path).close()
    with sqlite3.connect(path) as conn:
        assert conn.execute("SELECT COUNT(*) FROM model_blocking_packs").fetchone()[0] > 0
        conn.execute(corrupt)
    svc = InProcessService(tmp_path)
    try:
        model = _model(svc.fleet.zones)
    finally:
        svc.close()
    assert model == _model(_learned_at_once(path))


def test_a_route_that_cannot_be_read_is_marked_with_nothing_learned(
    generated: Path, tmp_path: Path
) -> None:
    path = _copy(generated, tmp_path)
    with sqlite3.connect(path) as conn:
        n = conn.execute("SELECT COUNT(*) FROM missions WHERE status = 'completed'").fetchone()[0]
        conn.execute(
            "UPDATE missions SET waypoints_json = '[{\"x\": 1}]' WHERE seq = "
            "(SELECT MIN(seq) FROM missions WHERE status = 'completed')"
        )
    svc = InProcessService(tmp_path)
    try:
        assert svc.fleet.zones.missions == n - 1
        model = _model(svc.fleet.zones)
    finally:
        svc.close()
    assert _unmarked(path) == 0  # not read again at every start
    assert model == _model(_learned_at_once(path))  # left out there too


def test_an_empty_history_stores_an_empty_model(tmp_path: Path) -> None:
    svc = InProcessService(tmp_path)
    try:
        assert svc.fleet.zones.missions == 0
    finally:
        svc.close()
    conn = connect(tmp_path / "ontime.db")
    try:
        assert learned.load(conn, ZoneHistory(FAB_MAP).key) == ZoneSums()
    finally:
        conn.close()
