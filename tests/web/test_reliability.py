"""The reliability diagram's reading of GET /history/forecast and its SVG, without a browser."""

from __future__ import annotations

import copy
import re
from typing import Any

import pytest

from service.schemas.calibration import CALIBRATION_EXAMPLE, ForecastCalibration
from web.reliability import PAD_L, PAD_R, SIZE, Calibration, reliability_svg


def example() -> dict[str, Any]:
    doc: dict[str, Any] = ForecastCalibration.model_validate(CALIBRATION_EXAMPLE).model_dump(
        mode="json"
    )
    return doc


def test_the_report_is_read_with_the_bins_that_hold_missions() -> None:
    doc = example()
    doc["at_start"]["bins"][3] = {**doc["at_start"]["bins"][3], "n": 0}
    doc["at_start"]["bins"][3]["mean_p_late"] = doc["at_start"]["bins"][3]["late_share"] = None
    report = Calibration.from_json(doc)
    sub, start = report.judged
    assert (sub.at, sub.n, sub.brier_skill, sub.p90_coverage) == ("submit", 200, 0.2302, 0.885)
    assert len(sub.points) == 10 and len(start.points) == 9
    assert sub.points[0].n == 71 and sub.points[0].mean_p_late == 0.0312


@pytest.mark.parametrize(
    ("change", "says"),
    [
        (lambda d: d.pop("completed"), "'completed'"),
        (lambda d: d["at_submit"].pop("bins"), "'bins'"),
        (lambda d: d["at_submit"].__setitem__("brier_skill", "high"), "brier_skill"),
        (lambda d: d["at_start"]["bins"][0].__setitem__("n", -1), "count"),
        (lambda d: d["at_start"]["bins"][0].__setitem__("late_share", None), "late_share"),
    ],
)
def test_a_report_of_another_shape_is_refused_naming_the_field(change: Any, says: str) -> None:
    doc = copy.deepcopy(example())
    change(doc)
    with pytest.raises(ValueError, match=re.escape(says)):
        Calibration.from_json(doc)


def test_the_svg_has_a_mark_per_bin_on_the_plot_and_the_figures() -> None:
    shown = reliability_svg(Calibration.from_json(example()))
    assert shown.count('class="ontime-bin"') == 20
    assert 'data-n-submit="200"' in shown and 'data-skill-submit="0.2302"' in shown
    assert "Brier skill <b>0.23</b>" in shown and "Brier skill <b>0.32</b>" in shown
    # the last bin at submit (0.9625, 1.0) sits near the top right corner
    x = PAD_L + (SIZE - PAD_L - PAD_R) * 0.9625
    assert f'cx="{x:.1f}"' in shown


def test_nothing_judged_says_so_and_no_skill_shows_a_dash() -> None:
    doc = example()
    for at in ("at_submit", "at_start"):
        doc[at] = {**doc[at], "n": 0, "brier_skill": None, "p90_coverage": None}
        doc[at]["bins"] = [
            {**b, "n": 0, "mean_p_late": None, "late_share": None} for b in doc[at]["bins"]
        ]
    assert "No completed mission" in reliability_svg(Calibration.from_json(doc))
    doc = example()
    doc["at_start"]["brier_skill"] = None
    assert "Brier skill <b>—</b>" in reliability_svg(Calibration.from_json(doc))
    assert "Reading" in reliability_svg(None)
