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
