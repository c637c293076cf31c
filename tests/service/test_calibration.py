"""The forecasts judged on the service's own history: the figures of a known set of forecasts
and outcomes, GET /history/forecast's window and its checks, the forecasts at submit and at
start kept across a restart."""

from __future__ import annotations

import sqlite3
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from service.fleet.calibration import BINS, Calibration, calibration
from service.store import db
from service.store import forecasts as forecasts_db
from service.store.forecasts import ForecastAt
from service.store.history import EndedWindow
from sim.forecast import ON_TIME_TOLERANCE_S, within_p90
from tests.service.inprocess import InProcessService

# The paper map's narrow aisle (tests/service/test_forecast.py): a 40 s obstacle there is
# waited for, and the leg (27.4 s at the recommended limits, 40 s planned) ends late.
TOP, BOTTOM = (50.0, 50.0), (70.0, 25.0)
LONG_WAIT = {"at_s": 8, "ahead_m": 3, "width_m": 0.8, "depth_m": 0.8, "lifetime_s": 40}
ACTIVE = ("queued", "running")


def leg_to(x: float, y: float, duration_s: float = 40.0) -> dict[str, float]:
    return {"x": x, "y": y, "theta": 0.0, "duration_s": duration_s}


# --- the figures ------------------------------------------------------------------------


def figures(
    tmp_path: Path, judged: list[tuple[float, float, float]], status: str = "completed"
) -> Calibration:
    """The figures at submit of missions stored with (P(late), lateness p90 [s], final
    lateness [s]), as the store sums them and the report makes them."""
    conn = db.connect(tmp_path / "figures.db")
    try:
        for i, (p_late, p90_s, lateness_s) in enumerate(judged):
            conn.execute(
                "INSERT INTO missions (id, robot_id, status, policy, start_json, "
                "waypoints_json, disturbances_json, deadline_s, margin_start_s, speed, "
                "created_at, created_unix, lateness_s, ended_unix) VALUES (?, 'r1', ?, "
                "'asap', '{}', '[]', '[]', 10, 1, 1, 't', 0, ?, ?)",
                (f"m-{i}", status, lateness_s, 100.0 + i),
            )
            forecasts_db.insert(
                conn,
                forecasts_db.ForecastRecord(
                    f"m-{i}", ForecastAt.SUBMIT, 0.0, p_late, 0.0, p90_s, 1000, 0, "0"
                ),
            )
        sums = forecasts_db.judged(conn, EndedWindow(), BINS, ON_TIME_TOLERANCE_S)
        assert {s.at for s in sums} <= {ForecastAt.SUBMIT}
        return calibration(sums)
    finally:
        conn.close()


def test_four_missions_give_the_figures_worked_out_by_hand(tmp_path: Path) -> None:
    c = figures(
        tmp_path,
        [
            (0.10, 0.0, 0.0),  # on time, as forecast
            (0.30, 2.0, 5.0),  # late, beyond its p90
            (0.80, 10.0, 4.0),  # late, within its p90
            (0.35, 1.0, 0.05),  # 0.05 s: on time (0.1 s tolerance), so within any p90
        ],
    )
    assert c.n == 4
    assert c.late_share == 0.5
    assert c.mean_p_late == pytest.approx((0.10 + 0.30 + 0.80 + 0.35) / 4)  # 0.3875
    # (0.1 - 0)^2 + (0.3 - 1)^2 + (0.8 - 1)^2 + (0.35 - 0)^2 = 0.6625, over 4
    assert c.brier == pytest.approx(0.1656, abs=1e-4)
    assert c.brier_climatology == 0.25  # 0.5 * (1 - 0.5)
    assert c.brier_skill == pytest.approx(1 - 0.165625 / 0.25, abs=1e-4)  # 0.3375
    assert c.p90_coverage == 0.75  # all but the second
    shown = {b.p_low: (b.n, b.mean_p_late, b.late_share) for b in c.bins if b.n}
    assert shown == {0.1: (1, 0.1, 0.0), 0.3: (2, 0.325, 0.5), 0.8: (1, 0.8, 1.0)}
    assert [b.p_low for b in c.bins] == [k / 10 for k in range(10)]
    assert all(b.mean_p_late is None and b.late_share is None for b in c.bins if not b.n)


@pytest.mark.parametrize("lateness_s", [0.0, 12.0])
def test_no_skill_when_every_mission_ended_alike(tmp_path: Path, lateness_s: float) -> None:
    """Climatology 0 (the window's own share late is 0 or 1): the skill is undefined."""
    c = figures(tmp_path, [(0.2, 0.0, lateness_s), (0.6, 3.0, lateness_s)])
    assert c.brier_climatology == 0.0 and c.brier_skill is None
    late = 1.0 if lateness_s else 0.0
    assert c.brier == pytest.approx(((0.2 - late) ** 2 + (0.6 - late) ** 2) / 2)


def test_nothing_judged_gives_no_figures_but_the_ten_empty_bins(tmp_path: Path) -> None:
    c = figures(tmp_path, [(0.5, 1.0, 3.0)], status="cancelled")
    figures_ = (c.late_share, c.mean_p_late, c.brier, c.brier_skill, c.p90_coverage)
    assert c.n == 0 and figures_ == (None,) * 5
    assert [b.n for b in c.bins] == [0] * 10


def test_a_forecast_on_a_bin_edge_is_in_the_bin_it_opens(tmp_path: Path) -> None:
    ps = (0.0, 0.0999, 0.1, 0.3, 0.7, 0.9, 0.95, 1.0)
    c = figures(tmp_path, [(p, 0.0, 0.0) for p in ps])
    assert [b.n for b in c.bins] == [2, 1, 0, 1, 0, 0, 0, 1, 0, 3]


def test_within_the_p90_or_on_time(tmp_path: Path) -> None:
    c = figures(tmp_path, [(0.5, 0.0, 0.09), (0.5, 0.0, 0.2), (0.5, 4.0, 4.0), (0.5, 4.0, 4.01)])
    assert c.p90_coverage == 0.5  # the 0.09 s (on time) and the 4.0 s at its p90


def test_the_stores_p90_coverage_is_the_benches_rule(tmp_path: Path) -> None:
    """The store sums `within_p90` in SQL: on the edges of both of its clauses, the same."""
    cases = [  # (lateness p90, final lateness) [s]
        (0.0, 0.0), (0.0, 0.09), (0.0, 0.1), (0.0, 0.11), (0.1, 0.11), (0.05, 3.0),
        (4.0, 4.0), (4.0, 4.01), (4.0, 3.99), (12.5, 0.0),
    ]  # fmt: skip
    c = figures(tmp_path, [(0.5, p90, late) for p90, late in cases])
    p90s, lateness = np.array(cases).T
    rule = within_p90(lateness, p90s)
    assert rule.tolist() == [True, True, True, False, False, False, True, False, True, True]
    assert c.p90_coverage == pytest.approx(float(rule.mean()))


# --- through the service ----------------------------------------------------------------


def run_all(svc: InProcessService, ids: list[str]) -> list[dict[str, Any]]:
    """Advance the sim until every mission of `ids` has ended; their details."""

    def done() -> bool:
        return all(svc.http.get(f"/missions/{i}").json()["status"] not in ACTIVE for i in ids)

    svc.until(done, 900, 2.0)
    return [svc.http.get(f"/missions/{i}").json() for i in ids]


def stored(path: Path, mission_id: str) -> dict[ForecastAt, forecasts_db.ForecastRecord]:
    conn = db.connect(path)
    try:
        return forecasts_db.of_mission(conn, mission_id)
    finally:
        conn.close()


def test_missions_run_to_their_end_are_judged_and_the_figures_survive_a_restart(
    tmp_path: Path,
) -> None:
    svc = InProcessService(tmp_path)
    try:
        r = svc.http.post("/robots", json={"id": "r1", "pose": {"x": TOP[0], "y": TOP[1]}})
        assert r.status_code == 201, r.text
        bodies = [
            {"robot_id": "r1", "waypoints": [leg_to(*BOTTOM)], "disturbances": [LONG_WAIT]},
            {"robot_id": "r1", "waypoints": [leg_to(*TOP)]},
            {"robot_id": "r1", "waypoints": [leg_to(*BOTTOM)]},
            {"robot_id": "r1", "waypoints": [leg_to(*TOP)]},
        ]
        created = []
        for body in bodies:
            r = svc.http.post("/missions", json=body)
            assert r.status_code == 201, r.text
            created.append(r.json())
        cancelled = created.pop()  # the last one, still queued: cancelled, not judged
        r = svc.http.post(f"/missions/{cancelled['id']}/cancel", json={})
        assert r.status_code == 200, r.text
        ended = run_all(svc, [c["id"] for c in created])
        assert [m["status"] for m in ended] == ["completed"] * 3
        assert ended[0]["lateness_s"] > 10  # the 40 s wait in the aisle
        # the second, queued behind it, is late too (its deadline was fixed at submit)
        late = [1.0 if m["lateness_s"] > 0.1 else 0.0 for m in ended]
        assert late[0] == 1.0 and late[-1] == 0.0
        svc.settle()
        got = svc.http.get("/history/forecast")
        assert got.status_code == 200, got.text
        report = got.json()
        path = svc.settings.db_path
        for i, c in enumerate(created):  # each 201's forecast is what was kept of it
            kept = stored(path, c["id"])
            # the model each was made with: none learned at submit (all posted first), and
            # at its start the missions completed before it
            assert kept[ForecastAt.SUBMIT].model_missions == 0
            assert kept[ForecastAt.START].model_missions == i
            f = kept[ForecastAt.SUBMIT]
            assert {
                "p_late": f.p_late,
                "lateness_p50_s": f.lateness_p50_s,
                "lateness_p90_s": f.lateness_p90_s,
                "samples": f.samples,
            } == c["forecast"]
            assert ForecastAt.START in kept
        # the first started at once on an idle robot: at start it is the same forecast
        first = stored(path, created[0]["id"])
        assert first[ForecastAt.START].p_late == first[ForecastAt.SUBMIT].p_late
    finally:
        svc.close()

    assert report["ended"] == 4 and report["completed"] == 3
    assert report["not_judged"] == {"cancelled": 1, "failed": 0, "interrupted": 0}
    p = [c["forecast"]["p_late"] for c in created]
    base = sum(late) / 3
    sub = report["at_submit"]
    assert sub["n"] == 3 and sub["without_forecast"] == 0
    assert sub["late_share"] == pytest.approx(base, abs=1e-4)
    assert sub["mean_p_late"] == pytest.approx(sum(p) / 3, abs=1e-4)
    brier = sum((pi - li) ** 2 for pi, li in zip(p, late, strict=True)) / 3
    assert sub["brier"] == pytest.approx(brier, abs=1e-4)
    assert sub["brier_climatology"] == pytest.approx(base * (1 - base), abs=1e-4)
    assert sub["brier_skill"] == pytest.approx(1 - brier / (base * (1 - base)), abs=1e-3)
    covered = [
        m["lateness_s"] <= c["forecast"]["lateness_p90_s"] or m["lateness_s"] <= 0.1
        for m, c in zip(ended, created, strict=True)
    ]
    assert sub["p90_coverage"] == pytest.approx(sum(covered) / 3, abs=1e-4)
    assert sum(b["n"] for b in sub["bins"]) == 3 and len(sub["bins"]) == 10
    assert report["at_start"]["n"] == 3

    again = InProcessService(tmp_path)  # the same database file, a new service
    try:
        assert again.http.get("/history/forecast").json() == report
        one = again.http.get("/history/forecast", params={"robot_id": "r1"}).json()
        assert one == report
    finally:
        again.close()


def test_a_window_counts_the_missions_that_ended_in_it(svc: InProcessService) -> None:
    r = svc.http.post("/robots", json={"id": "r1", "pose": {"x": TOP[0], "y": TOP[1]}})
    assert r.status_code == 201, r.text
    r = svc.http.post("/missions", json={"robot_id": "r1", "waypoints": [leg_to(*BOTTOM)]})
    assert r.status_code == 201, r.text
    (m,) = run_all(svc, [r.json()["id"]])
    ended_at = m["ended_at"]
    got = svc.http.get("/history/forecast", params={"since": ended_at}).json()
    assert got["completed"] == 1 and got["at_submit"]["n"] == 1
    assert got["since"] == ended_at and got["until"] is None
    before = svc.http.get("/history/forecast", params={"until": ended_at}).json()
    assert before["ended"] == 0 and before["at_submit"]["n"] == 0
    assert before["at_submit"]["brier"] is None and before["at_submit"]["brier_skill"] is None


@pytest.mark.parametrize(
    ("params", "field", "says"),
    [
        ({"since": "2025-01-02T10:00:00Z", "until": "2025-01-02T09:00:00Z"}, "until", "later"),
        ({"since": "2025-01-02T10:00:00Z", "until": "2025-01-02T10:00:00Z"}, "until", "later"),
        ({"since": "yesterday"}, "since", "ISO 8601"),
        ({"until": "nan"}, "until", "ISO 8601"),
        ({"since": "1700000000"}, "since", "ISO 8601"),
        ({"since": "3001-01-01T00:00:00Z"}, "since", "2999"),
        ({"robot_id": "r" * 65}, "robot_id", "64"),
    ],
)
def test_a_bad_window_is_a_422_naming_the_parameter(
    svc: InProcessService, params: dict[str, str], field: str, says: str
) -> None:
    r = svc.http.get("/history/forecast", params=params)
    assert r.status_code == 422, r.text
    (err,) = r.json()["detail"]
    assert err["loc"] == ["query", field], err
    assert says in err["msg"], err


def test_a_parameter_given_twice_is_a_422(svc: InProcessService) -> None:
    r = svc.http.get("/history/forecast?since=2025-01-02T10:00:00Z&since=2025-01-03T10:00:00Z")
    assert r.status_code == 422, r.text
    assert "since" in r.text


def test_a_robot_never_seen_is_a_404_and_a_removed_one_keeps_its_history(
    svc: InProcessService,
) -> None:
    r = svc.http.get("/history/forecast", params={"robot_id": "ghost"})
    assert r.status_code == 404, r.text
    assert "ghost" in r.json()["detail"]
    r = svc.http.post("/robots", json={"id": "r1", "pose": {"x": TOP[0], "y": TOP[1]}})
    assert r.status_code == 201, r.text
    assert svc.http.get("/history/forecast", params={"robot_id": "r1"}).status_code == 200
    r = svc.http.post("/missions", json={"robot_id": "r1", "waypoints": [leg_to(*BOTTOM)]})
    run_all(svc, [r.json()["id"]])
    assert svc.http.delete("/robots/r1").status_code in (200, 204)
    kept = svc.http.get("/history/forecast", params={"robot_id": "r1"})
    assert kept.status_code == 200, kept.text
    assert kept.json()["at_submit"]["n"] == 1


def test_the_forecasts_are_deleted_with_their_mission(tmp_path: Path) -> None:
    conn = db.connect(tmp_path / "t.db")
    try:
        conn.execute(
            "INSERT INTO missions (id, robot_id, status, policy, start_json, waypoints_json, "
            "disturbances_json, deadline_s, margin_start_s, speed, created_at, created_unix) "
            "VALUES ('m-1', 'r1', 'completed', 'asap', '{}', '[]', '[]', 10, 1, 1, 't', 0)"
        )
        for at in ForecastAt:
            forecasts_db.insert(
                conn, forecasts_db.ForecastRecord("m-1", at, 0.0, 0.2, 0.0, 3.0, 1000, 5, "0")
            )
        # a second forecast of the same moment keeps the first
        forecasts_db.insert(
            conn,
            forecasts_db.ForecastRecord("m-1", ForecastAt.SUBMIT, 9.0, 0.9, 0.0, 9.0, 1000, 6, "0"),
        )
        assert forecasts_db.of_mission(conn, "m-1")[ForecastAt.SUBMIT].p_late == 0.2
        conn.execute("DELETE FROM missions WHERE id = 'm-1'")
        assert conn.execute("SELECT COUNT(*) FROM forecasts").fetchone()[0] == 0
    finally:
        conn.close()


def test_a_history_of_version_5_migrates_with_its_missions_unjudged(tmp_path: Path) -> None:
    path = tmp_path / "old.db"
    raw = sqlite3.connect(path)
    for script in db.MIGRATIONS[:5]:
        raw.executescript(script)
    raw.execute("PRAGMA user_version = 5")
    raw.execute(
        "INSERT INTO missions (id, robot_id, status, policy, start_json, waypoints_json, "
        "disturbances_json, deadline_s, margin_start_s, speed, created_at, created_unix, "
        "lateness_s, ended_at, ended_unix) VALUES ('m-1', 'r1', 'completed', 'asap', "
        """'{"x": 0, "y": 0, "theta": 0}', '[]', '[]', 10, 1, 1, """
        "'2025-01-02T03:04:05.000Z', 1735787045, 0, '2025-01-02T03:04:15.000Z', 1735787055)"
    )
    raw.commit()
    raw.close()
    svc = InProcessService(tmp_path, db_path=path)
    try:
        got = svc.http.get("/history/forecast").json()
        assert got["completed"] == 1
        assert got["at_submit"]["n"] == 0 and got["at_submit"]["without_forecast"] == 1
    finally:
        svc.close()
