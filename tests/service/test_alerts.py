"""The alert engine: hysteresis on the margin, lateness once, completions."""

from __future__ import annotations

import numpy as np
import pytest

from service.alerts import AlertEngine
from service.messages import AlertMsg


def kinds(alerts: list[AlertMsg]) -> list[str]:
    return [a.type for a in alerts]


def test_a_margin_hovering_at_zero_sends_one_alert() -> None:
    engine = AlertEngine(enter_s=0.0, recover_s=0.5)
    rng = np.random.default_rng(7)
    sent = []
    for i, m in enumerate(rng.uniform(-0.3, 0.3, 2000)):
        sent += engine.on_sample("a", "m1", i * 0.01, "t", float(m), deadline_s=1e9)
    assert kinds(sent) == ["margin_negative"]


def test_negative_then_recovered_then_negative_again() -> None:
    engine = AlertEngine(enter_s=0.0, recover_s=0.5)
    margins = [2.0, -0.1, -3.0, 0.4, 0.6, 0.2, -0.01]
    sent = []
    for i, m in enumerate(margins):
        sent += engine.on_sample("a", "m1", float(i), "t", m, deadline_s=100)
    assert kinds(sent) == ["margin_negative", "margin_recovered", "margin_negative"]
    first = sent[0]
    assert first.predicted_lateness_s == pytest.approx(0.1)
    assert "0.1 s late" in first.message


def test_passing_the_deadline_sends_mission_late_once_and_completion_follows() -> None:
    engine = AlertEngine()
    sent = []
    for t in (179.0, 180.5, 181.0, 190.0):
        sent += engine.on_sample("a", "m1", t, "t", -5.0, deadline_s=180.0)
    sent += engine.on_completed("a", "m1", 199.8, "t", lateness_s=19.8)
    assert kinds(sent) == ["margin_negative", "mission_late", "mission_completed"]
    assert "19.8 s late" in sent[-1].message


def test_a_late_end_without_a_passed_deadline_still_says_late() -> None:
    engine = AlertEngine()
    sent = engine.on_completed("a", "m1", 180.2, "t", lateness_s=0.2)
    assert kinds(sent) == ["mission_late", "mission_completed"]
    assert kinds(engine.on_completed("a", "m2", 180.0, "t", lateness_s=0.05)) == [
        "mission_completed"
    ]


def test_hysteresis_needs_a_band() -> None:
    with pytest.raises(ValueError, match="hysteresis"):
        AlertEngine(enter_s=0.0, recover_s=0.0)
