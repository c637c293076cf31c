"""The traces' decimation: full rate for a recent window, then the first and last
samples, the first of each run of a mode and a leg, and one per bucket of mission time."""

from __future__ import annotations

import itertools
import math
import random
from pathlib import Path
from typing import Any

import pytest

from service import store as db
from service.store import decimate, history
from service.store.records import TelemetryRecord

T0 = 1_700_000_000.0  # [s] Unix at the first mission's start


def _trace(rng: random.Random, mission: str, start_unix: float, n: int) -> list[TelemetryRecord]:
    """`n` samples at 2 Hz with runs of modes and legs, some at one instant (events)."""
    out, t, mode, leg = [], 0.0, "moving", 0
    for _ in range(n):
        if rng.random() < 0.02:
            mode = rng.choice(["moving", "waiting", "bypassing", "yielding"])
        if rng.random() < 0.005:
            leg += 1
        when = start_unix + t
        out.append(TelemetryRecord(mission, "r1", t, "x", when, 0.0, 0.0, 0.0, 1.0, mode, leg,
                                   1.0, 0.0))  # fmt: skip
        t += 0.0 if rng.random() < 0.05 else 0.5
    return out


def _expected(samples: list[TelemetryRecord], keep_every_s: float) -> list[int]:
    """The indices a decimation keeps, by the rule, from the whole trace at once."""
    keep = []
    for k, s in enumerate(samples):
        if k == 0 or k == len(samples) - 1:
            keep.append(k)
            continue
        p = samples[k - 1]
        changes = (p.mode, p.leg) != (s.mode, s.leg)
        assert p.t_s is not None and s.t_s is not None
        if changes or math.floor(p.t_s / keep_every_s) != math.floor(s.t_s / keep_every_s):
            keep.append(k)
    return keep


@pytest.mark.parametrize("slice_s", [0.7, 7.0, 60.0, 1e9])
def test_a_decimated_trace_keeps_what_the_rule_keeps_wherever_the_slices_fall(
    tmp_path: Path, slice_s: float
) -> None:
    rng = random.Random(11)
    conn = db.connect(tmp_path / "h.db")
    traces = {m: _trace(rng, m, T0 + 400.0 * i, 2400) for i, m in enumerate(("m-a", "m-b"))}
    for rows in zip(*traces.values(), strict=True):  # interleaved, as the writer stores them
        for r in rows:
            history.insert_telemetry(conn, r)
    until = T0 + 1000.0  # m-a (0-1,200 s) half decimated, m-b (400-1,600 s) a third
    mark, removed = None, 0
    while True:
        done = decimate.decimate_slice(conn, mark, until, slice_s, 30.0)
        removed += done.removed
        if done.next_unix is None:
            break
        mark = done.next_unix
    assert decimate.mark(conn) == until
    for m, samples in traces.items():
        old = [s for s in samples if s.unix < until]
        kept = set(_expected(samples, 30.0))
        want = [s for k, s in enumerate(samples) if s.unix >= until or k in kept]
        got = history.trace(conn, m)
        assert [(s.t_s, s.mode, s.leg) for s in got] == [(s.t_s, s.mode, s.leg) for s in want]
        assert len([s for s in got if s.unix < until]) < len(old) / 5  # thinned
        assert got[0] == samples[0] and got[-1] == samples[-1]
    assert removed == sum(len(s) for s in traces.values()) - sum(
        len(history.trace(conn, m)) for m in traces
    )
    # again: nothing left to do before the mark
    assert decimate.decimate_slice(conn, until, until, slice_s, 30.0).removed == 0
    conn.close()


def test_samples_without_a_mission_time_and_after_the_window_are_kept(tmp_path: Path) -> None:
    conn = db.connect(tmp_path / "h.db")
    for i in range(100):
        idle = TelemetryRecord(None, "r1", None, "x", T0 + i, 0.0, 0.0, 0.0, 0.0, "idle", None,
                               None, None)  # fmt: skip
        history.insert_telemetry(conn, idle)
    assert decimate.decimate_slice(conn, None, T0 + 1e6, 1e9, 60.0).removed == 0
    assert conn.execute("SELECT COUNT(*) FROM telemetry").fetchone()[0] == 100
    conn.close()


def test_the_service_decimates_a_trace_past_its_full_rate_window(
    tmp_path: Path, history_backend: dict[str, Any]
) -> None:
    """Scenario 4 run to its end through the service; seven hours on, its trace keeps its
    first and last samples, every mode it went through, and a sample at least every 60 s
    of mission time; the mission itself is unchanged; a second run removes nothing."""
    from service.schemas import mission_to_dict
    from sim.scenarios import paper_mission
    from tests.service.inprocess import InProcessService

    svc = InProcessService(tmp_path, **history_backend)
    try:
        assert svc.http.post("/robots", json={"id": "r1", "pose": {"x": 0, "y": 0}}).is_success
        m = svc.http.post("/missions", json={**mission_to_dict(paper_mission(4)), "robot_id": "r1"})
        mid = m.json()["id"]
        svc.until(lambda: svc.http.get(f"/missions/{mid}").json()["status"] == "completed", 400)
        before = svc.http.get(f"/missions/{mid}").json()
        full = svc.http.get(f"/missions/{mid}/trace").json()["samples"]
        assert svc.run(svc.fleet.retention.decimate()) == 0  # within the window
        later = svc.clock.unix_now() + 7 * 3600.0
        removed = svc.run(svc.fleet.retention.decimate(later))
        thin = svc.http.get(f"/missions/{mid}/trace").json()["samples"]
        assert removed == len(full) - len(thin) and len(thin) < len(full) / 4
        assert thin[0] == full[0] and thin[-1] == full[-1]
        assert {s["mode"] for s in thin} == {s["mode"] for s in full}
        assert max(b["t_s"] - a["t_s"] for a, b in itertools.pairwise(thin)) <= 60.0
        assert svc.http.get(f"/missions/{mid}").json() == before
        assert svc.run(svc.fleet.retention.decimate(later)) == 0
    finally:
        svc.close()
