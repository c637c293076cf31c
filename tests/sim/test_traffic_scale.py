"""The traffic rules at fleet scale decide as every pair does: `Traffic` (broad phase,
indexes, cells kept from the last decision) against `Traffic(cull=False)` on snapshots of
100, 300 and 1000 robots in crossing flows and parallel lanes, and along fleet runs."""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np
import pytest

from cli.benchmarks.traffic import aisle_specs
from sim.fabmap import load_map
from sim.fleetrun import simulate_fleet
from sim.traffic import Agent, Traffic, TrafficView
from sim.traffic_fleets import Mover, agents_at, crossing_flows, parallel_lanes

PAPER = load_map("paper")
LAYOUTS = {"crossing": crossing_flows, "lanes": parallel_lanes}
UPDATE = Traffic.update  # (the fleet runs below patch it to decide both ways)


def _state(traffic: Traffic) -> dict[str, Any]:
    """What a decision leaves for the next one: cells held, robots aside, orders, rings."""
    held = traffic.grants.held
    return {
        "held": {rid: (keys.tolist(), ang.tolist()) for rid, (keys, ang) in held.items()},
        "refuges": dict(traffic.aside.refuges),
        "rejoining": set(traffic.aside.rejoining),
        "clearing": dict(traffic.aside.clearing),
        "yields": dict(traffic.yields),
        "deadlocks": list(traffic.deadlocks),
        "took": {rid: k.tolist() for rid, k in traffic.grants.took.items()},
    }


def _decide_both(culled: Traffic, every: Traffic, agents: list[Agent], t_s: float) -> TrafficView:
    view = UPDATE(culled, agents, t_s)
    assert view == UPDATE(every, agents, t_s), f"the views part at {t_s} s"
    assert _state(culled) == _state(every), f"the states part at {t_s} s"
    return view


def _fleet(layout: str, n: int) -> list[Mover]:
    movers = LAYOUTS[layout](PAPER, n, seed=1)
    assert len(movers) == n
    return movers


@pytest.mark.parametrize("n", [100, 300])
@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_decisions_equal_every_pair_on_snapshots(layout: str, n: int) -> None:
    """Decisions 0.1 s apart from 3 s of driving on (every robot under way, some still
    before their start), then 1 s apart: the same views and the same state kept."""
    movers = _fleet(layout, n)
    culled, every = Traffic(PAPER), Traffic(PAPER, cull=False)
    views = [
        _decide_both(culled, every, agents_at(movers, t), t) for t in (3.0, 3.1, 3.2, 4.2, 5.2)
    ]
    # the rules had work to do: robots wait and hold stretches; across the flows some
    # stand where others must pass and are sent aside
    assert all(v.waits() and v.reserved for v in views)
    assert culled.aside.refuges or layout == "lanes"


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_a_decision_on_1000_robots_equals_every_pair(layout: str) -> None:
    """1000 robots decided four times by the culled rules; the fifth decision, from the
    state the four left, made by both."""
    movers = _fleet(layout, 1000)
    culled = Traffic(PAPER)
    for t in (3.0, 3.1, 3.2, 3.3):
        culled.update(agents_at(movers, t), t)
    # the map's narrow stretches come along (the same table both would look up)
    every = copy.deepcopy(culled, {id(PAPER): PAPER})
    every.cull = False
    every._last_paths = {}
    view = _decide_both(culled, every, agents_at(movers, 3.4), 3.4)
    assert len(view.waits()) > 500 and view.reserved


@pytest.mark.parametrize("case", ["swap", "platoon"])
def test_every_decision_of_an_aisle_run_equals_every_pair(
    case: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The narrow aisle's swap and platoon (refuges, aisles held whole, platoons), as
    `simulate_fleet` runs them: every decision of the run made by both."""
    every = Traffic(PAPER, cull=False)
    views: list[TrafficView] = []

    def both(self: Traffic, agents: list[Agent], t_s: float) -> TrafficView:
        view = _decide_both(self, every, agents, t_s)
        views.append(view)
        return view

    monkeypatch.setattr(Traffic, "update", both)
    result = simulate_fleet(aisle_specs()[case], PAPER, max_s=400.0)
    assert len(views) > 1000
    assert any(v.waits() for v in views) and any(v.reserved for v in views)
    assert all(m["status"] == "completed" for o in result.robots.values() for m in o.missions)


def test_layouts_are_seeded_spaced_and_clear_of_the_fixtures() -> None:
    for layout, make in LAYOUTS.items():
        movers = make(PAPER, 300, seed=4)
        assert movers == make(PAPER, 300, seed=4), layout
        assert movers != make(PAPER, 300, seed=5), layout
        starts = np.array([(m.route[0].x0, m.route[0].y0) for m in movers])
        gaps = np.hypot(*(starts[:, None, :] - starts[None, :, :]).transpose(2, 0, 1))
        np.fill_diagonal(gaps, math.inf)
        assert gaps.min() >= (2.0 if layout == "crossing" else 1.15) - 1e-9, layout
        for m in movers:
            out, back = m.route
            assert (out.x1, out.y1) == (back.x0, back.y0) and (back.x1, back.y1) == (out.x0, out.y0)
            assert PAPER.segment_is_free((out.x0, out.y0), (out.x1, out.y1), 0.54)
    with pytest.raises(ValueError, match="holds only"):
        crossing_flows(PAPER, 5000)


def test_agents_drive_out_and_back_then_stand() -> None:
    m = parallel_lanes(PAPER, 1, seed=2)[0]
    length = m.route[0].length_m
    before = agents_at([m], m.start_s)[0]
    assert before.speed_mps == 0.0 and before.s_m == 0.0 and len(before.route) == 2
    mid = agents_at([m], m.start_s + 1.5 * length / m.speed_mps)[0]
    assert len(mid.route) == 1 and math.isclose(mid.s_m, length / 2)
    assert math.isclose(math.hypot(mid.x - mid.route[0].x0, mid.y - mid.route[0].y0), length / 2)
    done = agents_at([m], m.start_s + 3 * length / m.speed_mps)[0]
    assert not done.route and (done.x, done.y) == (m.route[0].x0, m.route[0].y0)
