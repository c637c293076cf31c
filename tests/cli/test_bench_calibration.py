"""The calibration bench runs on a small history and reports what it judged."""

from __future__ import annotations

from cli.benchmarks.calibration import bench_report, bench_start_forecast


def test_the_report_bench_judges_every_mission_it_stored() -> None:
    got = bench_report(missions=300, repeats=1)
    assert got["history_missions"] == 300
    assert got["history_forecast_report_ms"] > 0 and got["history_lateness_report_ms"] > 0
    # the bench's forecasts are drawn calibrated (late with probability P(late)): skill > 0
    assert 0.0 < got["history_forecast_skill_at_submit"] < 1.0


def test_the_start_forecast_bench_times_a_forecast() -> None:
    assert bench_start_forecast(repeats=2)["start_forecast_ms_median"] > 0
