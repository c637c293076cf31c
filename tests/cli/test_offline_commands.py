"""`ontime simulate` and `ontime paper`: what they print, and clear errors on bad files."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from cli import main as cli
from service.schemas import mission_to_dict
from sim.scenarios import paper_mission


def ontime(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "cli.main", *args], capture_output=True, text=True, check=False
    )


@pytest.fixture(scope="module")
def paper_json() -> dict:
    done = ontime("paper", "--json")
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def test_paper_json_has_the_documented_shape(paper_json: dict) -> None:
    legs = paper_json["legs"]
    assert [leg["t_min_s"] for leg in legs] == [55.88, 50.97, 48.01]
    assert [leg["t_min_paper_s"] for leg in legs] == [58.2, 53.0, 49.8]
    for leg in legs:
        assert set(leg) >= {
            "index",
            "distance_m",
            "duration_s",
            "t_min_s",
            "t_min_paper_s",
            "t_min_max_s",
        }
    sc = {s["id"]: s for s in paper_json["scenarios"]}
    assert sorted(sc) == [1, 2, 3, 4]
    for s in sc.values():
        assert set(s) >= {
            "id",
            "final_delay_s",
            "paper_final_delay_s",
            "leg_delays_s",
            "obstacles",
            "max_tracking_error_m",
            "peak_speed_mps",
            "margin_start_s",
            "mission",
        }
        assert abs(s["final_delay_s"] - s["paper_final_delay_s"]) <= 2.0
    assert [o["action"] for o in sc[2]["obstacles"]] == ["bypass_left", "wait", "bypass_right"]
    assert sc[1]["margin_start_s"] == pytest.approx(61.0, abs=0.1)


def test_each_scenario_replays_through_simulate(paper_json: dict, tmp_path: Path) -> None:
    sc4 = next(s for s in paper_json["scenarios"] if s["id"] == 4)
    f = tmp_path / "sc4.json"
    f.write_text(json.dumps(sc4["mission"]))
    done = ontime("simulate", str(f), "--json")
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert out["final_lateness_s"] == pytest.approx(sc4["final_delay_s"], abs=0.01)
    assert [leg["index"] for leg in out["legs"]] == [1, 2, 3]
    assert set(out["timeline"]) == {
        "t_s",
        "x",
        "y",
        "theta",
        "speed_mps",
        "v_ref_mps",
        "margin_s",
        "mode",
    }
    t = out["timeline"]["t_s"]
    assert t[1] - t[0] == pytest.approx(0.1)  # 10 Hz
    assert [o["action"] for o in out["obstacles"]] == ["bypass_left", "wait"]


def test_simulate_writes_figures(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "m.json"
    f.write_text(json.dumps(mission_to_dict(paper_mission(1))))
    assert cli.main(["simulate", str(f), "--out", str(tmp_path / "figs")]) == 0
    assert "final lateness: 0.00 s" in capsys.readouterr().out
    pngs = sorted(p.name for p in (tmp_path / "figs").glob("*.png"))
    assert pngs == ["fig4_paths.png", "fig5_profiles.png", "fig6_xy.png", "fig7_margin.png"]
    assert all((tmp_path / "figs" / n).stat().st_size > 10_000 for n in pngs)


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ("{not json", "is not valid JSON"),
        (
            '{"start": {"x": 0, "y": 0}, "waypoints": []}',
            "waypoints: List should have at least 1 item",
        ),
        (
            '{"start": {"x": 0, "y": 0}, "waypoints": [{"x": 50, "y": 50, "duration_s": 40}]}',
            "leg 1 needs at least 55.88 s at the recommended limits; 40 s was planned",
        ),
        (
            '{"start": {"x": 0, "y": 0}, "speed": 3,'
            ' "waypoints": [{"x": 50, "y": 50, "duration_s": 60}]}',
            "speed: unknown field, remove it",
        ),
        (
            '{"start": {"x": 0, "y": 0}, "waypoints": [{"x": 1e999, "y": 0, "duration_s": 60}]}',
            "waypoints[0].x: Input should be a finite number",
        ),
        (
            '{"start": {"x": 0, "y": 0}, "waypoints": [{"x": 0, "y": 0, "duration_s": 60}]}',
            "leg 1 has zero length",
        ),
        (
            '{"start": {"x": 0, "y": 0}, "waypoints": [{"x": 500, "y": 0, "duration_s": 600}]}',
            "outside map 'paper'",
        ),
        (
            '{"start": {"x": 0, "y": 0}, "waypoints": [{"x": 60, "y": 20, "duration_s": 600}]}',
            "runs through equipment",
        ),
    ],
)
def test_a_bad_mission_file_gets_a_message_and_status_2(
    tmp_path: Path, body: str, message: str
) -> None:
    f = tmp_path / "bad.json"
    f.write_text(body)
    done = ontime("simulate", str(f))
    assert done.returncode == 2
    assert message in done.stderr
    assert "Traceback" not in done.stderr


def test_a_missing_file_and_an_unknown_map(tmp_path: Path) -> None:
    done = ontime("simulate", str(tmp_path / "nope.json"))
    assert done.returncode == 2 and "cannot read" in done.stderr
    f = tmp_path / "m.json"
    f.write_text(json.dumps(mission_to_dict(paper_mission(1))))
    done = ontime("simulate", str(f), "--map", "atlantis")
    assert done.returncode == 2 and "paper" in done.stderr and "Traceback" not in done.stderr


def _wp(x: float, y: float, d: float) -> dict[str, float]:
    return {"x": x, "y": y, "theta": 0.0, "duration_s": d}


def test_a_fleet_file_runs_its_robots_in_one_world(tmp_path: Path) -> None:
    """The README's fleet file: b goes through the narrow aisle first, a waits for it."""
    fleet = {
        "robots": [
            {"id": "a", "start": {"x": 50, "y": 56, "theta": 0}},
            {"id": "b", "start": {"x": 96, "y": -1, "theta": 0}},
        ],
        "missions": [
            {"robot_id": "a", "waypoints": [_wp(50, 50, 15), _wp(90, 0, 85), _wp(90, -8, 15)]},
            {"robot_id": "b", "waypoints": [_wp(90, 0, 15), _wp(50, 50, 70), _wp(44, 56, 15)]},
        ],
    }
    f = tmp_path / "fleet.json"
    f.write_text(json.dumps(fleet))
    done = ontime("simulate", str(f), "--json")
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert set(out) == {"robots", "min_clearance_m", "collisions", "deadlocks"}
    assert out["collisions"] == [] and out["deadlocks"] == [] and out["min_clearance_m"] > 0
    a, b = out["robots"]["a"], out["robots"]["b"]
    assert set(a) == {"final_lateness_s", "missions", "delays", "timeline"}
    assert b["final_lateness_s"] == 0.0 and a["final_lateness_s"] > 5
    assert {d["cause"] for d in a["delays"]} == {"robot:b"}
    assert sum(d["lateness_share_s"] for d in a["delays"]) == pytest.approx(a["final_lateness_s"])


@pytest.mark.parametrize(
    ("fleet", "message"),
    [
        ({"robots": []}, "robots: List should have at least 1 item"),
        (
            {"robots": [{"id": "a", "start": {"x": 0, "y": 0}}],
             "missions": [{"robot_id": "z", "waypoints": [_wp(10, 0, 30)]}]},
            "'z' is not among the robots",
        ),
        (
            {"robots": [{"id": "a", "start": {"x": 0, "y": 0}},
                        {"id": "b", "start": {"x": 0.5, "y": 0}}]},
            "start 0.50 m apart",
        ),
        (
            {"robots": [{"id": "a", "start": {"x": 0, "y": 0}},
                        {"id": "a", "start": {"x": 9, "y": 0}}]},
            "given twice",
        ),
        ({"robots": [{"id": "a", "start": {"x": 50, "y": 24}}]}, "inside a fixture"),
    ],
)  # fmt: skip
def test_a_bad_fleet_file_gets_a_message_and_status_2(
    tmp_path: Path, fleet: dict, message: str
) -> None:
    f = tmp_path / "bad.json"
    f.write_text(json.dumps(fleet))
    done = ontime("simulate", str(f))
    assert done.returncode == 2, done.stdout
    assert message in done.stderr, done.stderr
    assert "Traceback" not in done.stderr


def test_simulate_forecast_answers_the_what_if_without_running(tmp_path: Path) -> None:
    f = tmp_path / "paper.json"
    f.write_text(json.dumps(mission_to_dict(paper_mission(4))))
    done = ontime("simulate", str(f), "--forecast", "--json")
    assert done.returncode == 0, done.stderr
    got = json.loads(done.stdout)
    assert [leg["planned_end_s"] for leg in got["legs"]] == [60.0, 120.0, 180.0]
    assert got["margin_s"] == pytest.approx(61.0, abs=0.01)
    fc = got["forecast"]
    assert fc["samples"] == 1000
    assert 0.0 < fc["p_late"] < 1.0
    assert fc["lateness_p50_s"] <= fc["lateness_p90_s"]
    assert "timeline" not in got  # nothing was run
    again = ontime("simulate", str(f), "--forecast", "--json")
    assert json.loads(again.stdout)["forecast"] == fc  # seeded


def test_simulate_forecast_refuses_no_samples(tmp_path: Path) -> None:
    f = tmp_path / "paper.json"
    f.write_text(json.dumps(mission_to_dict(paper_mission(1))))
    done = ontime("simulate", str(f), "--forecast", "--samples", "0")
    assert done.returncode == 2
    assert "--samples must be at least 1" in done.stderr
