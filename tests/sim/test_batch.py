"""The batched continuous part against the scalar code it batches: each kernel on random
states, the noise each robot draws, and whole missions through `BatchedRobots`.

The compiled kernels (numba) call the C library's `cos`, `sin` and `atan2` as Python
does and do the scalar code's operations in its order: every result is the scalar one to
the bit. The numpy kernels do the same operations in the same order, but `np.cos`,
`np.sin` and `np.arctan2` are numpy's own loops (SIMD on some machines), which may differ
from the C library in the last bit: the kernels that call them (plant, control) are held
to 1e-12 relative, the others (measurement, estimate, reference) to the bit.
"""

from __future__ import annotations

import math
from types import ModuleType

import numpy as np
import pytest

from sim import batch, batch_kernels, model, profiles
from sim.batch import BatchedRobots, kernels, numba_available, pack_line
from sim.batch_kernels import REF_ROWS, KernelParams
from sim.control import Controller, Line, Reference
from sim.estimator import Estimator
from sim.fabmap import load_map
from sim.params import SimConfig
from sim.planning import plan_mission
from sim.profiles import MAX, REC
from sim.robot import RobotSim
from sim.scenarios import paper_mission
from sim.types import MissionSpec, Obstacle, Pose, Waypoint

BACKENDS = ["numpy", pytest.param("numba", marks=pytest.mark.skipif(
    not numba_available(), reason="numba is not installed"))]  # fmt: skip
CONFIG = SimConfig()
KP = KernelParams.of(CONFIG)
N = 400


def module(backend: str) -> ModuleType:
    if backend == "numba":
        from sim import batch_numba

        return batch_numba
    return batch_kernels


def assert_same(backend: str, got: np.ndarray, want: np.ndarray, trig: bool) -> None:
    """To the bit, except numpy's trigonometric loops: 1e-12 relative (module docstring)."""
    if trig and backend == "numpy":
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)
    else:
        np.testing.assert_array_equal(got, want)


def random_states(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 6): poses anywhere on a fab floor, headings all round, fab-robot speeds."""
    x = np.empty((n, 6))
    x[:, 0:2] = rng.uniform(-150, 150, (n, 2))
    x[:, 2] = rng.uniform(-4, 4, n)
    x[:, 3:5] = rng.uniform(-2, 2, (n, 2))
    x[:, 5] = rng.uniform(-1, 1, n)
    return x


@pytest.mark.parametrize("backend", BACKENDS)
def test_plant_step_is_model_step(backend: str) -> None:
    rng = np.random.default_rng(1)
    xs = random_states(rng, N)
    us = rng.uniform(-60, 60, (N, 4))
    want = np.array(
        [
            model.step(tuple(x), tuple(u), CONFIG.dt_s, CONFIG.robot)
            for x, u in zip(xs, us, strict=True)
        ]
    )
    x = np.ascontiguousarray(xs.T)
    module(backend).plant_step(x, np.ascontiguousarray(us.T), KP)
    assert_same(backend, x.T, want, trig=True)


def test_measurement_is_the_sensors_and_moves_each_robots_index() -> None:
    rng = np.random.default_rng(2)
    xs = np.ascontiguousarray(random_states(rng, N).T)
    block = rng.standard_normal((N, 5, 3))
    index = rng.integers(0, 5, N)
    start = index.copy()
    rows = batch_kernels.take_noise(block, index)
    y = batch_kernels.measure(xs, rows, KP)
    s = CONFIG.sensors
    for i in range(N):
        n = block[i, start[i]].tolist()
        x = xs[:, i].tolist()
        want = (
            x[0] + n[0] * s.sigma_xy_m,
            x[1] + n[1] * s.sigma_xy_m,
            x[2] + n[2] * s.sigma_theta_rad,
        )
        assert tuple(y[:, i].tolist()) == want
    np.testing.assert_array_equal(index, start + 1)


def scalar_estimators(rng: np.random.Generator, n: int) -> list[Estimator]:
    """Filters a random number of periods after their start, at random estimates."""
    s = CONFIG.sensors
    out = []
    for x in random_states(rng, n):
        est = Estimator.start(tuple(x[:3]), s.sigma_xy_m, s.sigma_theta_rad, 0.05)
        for _ in range(int(rng.integers(0, 30))):
            est.step((0.0, 0.0, 0.0), tuple(x[:3]), CONFIG.dt_s)
        est.x = x.tolist()
        out.append(est)
    return out


@pytest.mark.parametrize("backend", BACKENDS)
def test_estimate_is_the_kalman_filter_step_with_headings_across_pi(backend: str) -> None:
    rng = np.random.default_rng(3)
    ests = scalar_estimators(rng, N)
    acc = rng.uniform(-0.6, 0.6, (N, 3))
    y = np.array([e.x[:3] for e in ests]) + rng.normal(0, 0.02, (N, 3))
    across = rng.random(N) < 0.2  # the estimate just below +π, the measurement past -π
    for i in np.flatnonzero(across):
        ests[i].x[2] = math.pi - 0.001
        y[i, 2] = -math.pi + 0.002
    x = np.array([e.x for e in ests]).T.copy()
    p = np.array(
        [(e.xy.p00, e.xy.p01, e.xy.p11, e.th.p00, e.th.p01, e.th.p11) for e in ests]
    ).T.copy()
    for i, e in enumerate(ests):
        e.step(tuple(acc[i]), tuple(y[i]), CONFIG.dt_s)
    module(backend).estimate(x, p, np.ascontiguousarray(acc.T), np.ascontiguousarray(y.T), KP)
    assert_same(backend, x.T, np.array([e.x for e in ests]), trig=False)
    want_p = [(e.xy.p00, e.xy.p01, e.xy.p11, e.th.p00, e.th.p01, e.th.p11) for e in ests]
    assert_same(backend, p.T, np.array(want_p), trig=False)
    assert (np.abs(x[2][across]) > 3.0).all()  # innovated on the circle, not across it


def random_lines(rng: np.random.Generator, n: int) -> list[Line]:
    """Lines of every kind the navigator sets, with every kind of profile."""
    lines: list[Line] = []
    spec = MissionSpec(Pose(0, 0, 0), (Waypoint(40, 30, 0.5, 60.0), Waypoint(70, 0, -1.0, 60.0)))
    plan = plan_mission(spec, REC, MAX)
    for k in range(n):
        kind = k % 6
        lp = plan.legs[k % 2]
        t0 = float(rng.uniform(0, 100))
        if kind == 0:
            p0 = tuple(rng.uniform(-50, 50, 2))
            p1 = tuple(rng.uniform(-50, 50, 2))
            lines.append(Line.between(p0, p1, float(rng.uniform(-3, 3)), REC, t0))
        elif kind == 1:
            lines.append(Line.hold(*rng.uniform(-50, 50, 2), float(rng.uniform(-3, 3)), t0))
        elif kind == 2:
            s0, e0 = rng.uniform(0, 20), rng.uniform(-2, 2)
            lines.append(
                Line.offset(
                    lp, s0, e0, s0 + rng.uniform(0.5, 10), 0.0, 0.2, REC, t0, rng.uniform(0, 1)
                )
            )
        elif kind == 3:  # a catch-up: up to five phases
            s0 = float(rng.uniform(0, 20))
            prof = profiles.catch_up(lp.profile, s0, 0.0, lp.profile.t0 + 20.0, lp.distance_m, MAX)
            lines.append(Line.along(lp, prof))
        elif kind == 4:  # a deadline fit: four phases
            prof = profiles.fit_duration(
                5.0, 1.0, lp.distance_m, float(rng.uniform(40, 80)), MAX, t0
            )
            lines.append(Line.along(lp, prof))
        else:
            prof = profiles.stop_at(
                10.0, float(rng.uniform(0, 1.3)), float(rng.uniform(10, 14)), REC, t0, 1.0
            )
            lines.append(Line.along(lp, prof))
    return lines


@pytest.mark.parametrize("backend", BACKENDS)
def test_reference_is_line_at_before_during_and_after_the_profile(backend: str) -> None:
    rng = np.random.default_rng(4)
    lines = random_lines(rng, N)
    width = max(len(ln.profile.accels) for ln in lines) + 2
    packed = [pack_line(ln, width) for ln in lines]
    line = np.array([p[0] for p in packed]).T.copy()
    tb, sb, vb, ab = (np.array([p[j] for p in packed]) for j in (1, 2, 3, 4))
    tau = np.array([rng.uniform(ln.profile.t0 - 2, ln.profile.t_end + 5) for ln in lines])
    tau[::7] = [ln.profile.t0 for ln in lines[::7]]  # on the boundaries, too
    tau[3::7] = [ln.profile.boundaries[0][-1] for ln in lines[3::7]]
    ref = module(backend).reference(tau, line, tb, sb, vb, ab)
    want = []
    for ln, t in zip(lines, tau.tolist(), strict=True):
        r = ln.at(t)
        want.append((r.x, r.y, r.theta, r.vx, r.vy, r.omega, r.ax, r.ay, r.alpha, r.speed_mps))
    assert_same(backend, ref.T, np.array(want), trig=False)
    assert max(len(ln.profile.accels) for ln in lines) >= 4


def test_pack_line_refuses_a_profile_wider_than_its_columns() -> None:
    line = random_lines(np.random.default_rng(5), 4)[3]
    with pytest.raises(ValueError, match="columns"):
        pack_line(line, len(line.profile.accels))


def random_refs(rng: np.random.Generator, n: int) -> np.ndarray:
    ref = np.empty((n, REF_ROWS))
    ref[:, :6] = random_states(rng, n)
    ref[:, 6:9] = rng.uniform(-0.5, 0.5, (n, 3))
    ref[:, 9] = rng.uniform(-1.8, 1.8, n)
    return ref


@pytest.mark.parametrize("backend", BACKENDS)
def test_control_is_the_feedback_linearising_controller(backend: str) -> None:
    rng = np.random.default_rng(6)
    refs = random_refs(rng, N)
    est = random_states(rng, N)
    est[:, :3] = refs[:, :3] + rng.normal(0, 0.05, (N, 3))
    est[::5, 2] = refs[::5, 2] + rng.uniform(-7, 7, len(est[::5]))  # headings a turn apart
    ctrl = Controller.from_params(CONFIG.controller, CONFIG.robot)
    want_acc, want_u = [], []
    for r, e in zip(refs.tolist(), est.tolist(), strict=True):
        out = ctrl.update(Reference(0.0, *r), e)
        want_acc.append(out.accel)
        want_u.append(out.torques)
    acc, u = module(backend).control(np.ascontiguousarray(refs.T), np.ascontiguousarray(est.T), KP)
    assert_same(backend, acc.T, np.array(want_acc), trig=True)
    assert_same(backend, u.T, np.array(want_u), trig=True)


@pytest.mark.parametrize("backend", BACKENDS)
def test_one_period_in_two_calls_is_the_kernels_in_turn(backend: str) -> None:
    """`sense` and `act` (fused loops in numba) against the same backend's kernels one by
    one, to the bit."""
    rng = np.random.default_rng(7)
    n = 300
    x_true = np.ascontiguousarray(random_states(rng, n).T)
    x_est = x_true + rng.normal(0, 0.01, x_true.shape)
    cov = np.abs(rng.normal(1e-4, 1e-5, (6, n)))
    acc = rng.uniform(-0.5, 0.5, (3, n))
    block = rng.standard_normal((n, 4, 3))
    index = rng.integers(0, 4, n)
    estimating = rng.random(n) < 0.8
    lines = random_lines(rng, n)
    packed = [pack_line(ln, 8) for ln in lines]
    line = np.array([p[0] for p in packed]).T.copy()
    tb, sb, vb, ab = (np.array([p[j] for p in packed]) for j in (1, 2, 3, 4))
    tau = np.array([rng.uniform(ln.profile.t0 - 1, ln.profile.t_end + 1) for ln in lines])

    m = module(backend)
    want_x, want_est, want_cov, want_idx = x_true.copy(), x_est.copy(), cov.copy(), index.copy()
    y_want = batch_kernels.measure(want_x, batch_kernels.take_noise(block, want_idx), KP)
    sub = np.flatnonzero(estimating)
    e_sub, c_sub = want_est[:, sub], want_cov[:, sub]
    m.estimate(e_sub, c_sub, acc[:, sub], y_want[:, sub], KP)
    want_est[:, sub], want_cov[:, sub] = e_sub, c_sub
    ref_want = m.reference(tau, line, tb, sb, vb, ab)
    acc_want, u_want = m.control(ref_want, want_est, KP)
    err_want = [
        math.hypot(a - b, c - d)
        for a, b, c, d in zip(want_x[0], ref_want[0], want_x[1], ref_want[1], strict=True)
    ]
    m.plant_step(want_x, u_want, KP)

    k = kernels(backend)
    y = np.empty((3, n))
    k.sense(x_true, x_est, cov, acc, block, index, estimating, y, KP)
    np.testing.assert_array_equal(y, y_want)
    np.testing.assert_array_equal(index, want_idx)
    np.testing.assert_array_equal(x_est, want_est)
    np.testing.assert_array_equal(cov, want_cov)
    ref, u, err = np.empty((REF_ROWS, n)), np.empty((4, n)), np.empty(n)
    k.act(tau, line, tb, sb, vb, ab, x_est, x_true, ref, acc, u, err, KP)
    np.testing.assert_array_equal(ref, ref_want)
    np.testing.assert_array_equal(acc, acc_want)
    np.testing.assert_array_equal(u, u_want)
    np.testing.assert_array_equal(x_true, want_x)
    # math.hypot is not the C library's hypot (nor numpy's): the last bit may differ
    np.testing.assert_allclose(err, err_want, rtol=1e-12)


# ---------------------------------------------------------------------- BatchedRobots


def run_side_by_side(
    specs: list[MissionSpec], backend: str, seeds: list[int] | None = None
) -> tuple[float, list[RobotSim], list[RobotSim], list[list[object]], list[list[object]]]:
    """Each mission on its own robot (its obstacles in its own world), scalar and batched
    in step: (the largest distance between twins' true positions at any period [m], the
    scalar robots, the batched ones, their events)."""
    fab = load_map("paper")
    seeds = seeds or [0] * len(specs)

    def fleet() -> list[RobotSim]:
        robots = []
        for spec, seed in zip(specs, seeds, strict=True):
            r = RobotSim(spec.start, fab, seed=seed)
            r.start_mission(spec, "m")
            robots.append(r)
        return robots

    scalar, batched = fleet(), fleet()
    group = BatchedRobots(batched, backend)
    worlds: list[list[Obstacle]] = [[] for _ in specs]
    worlds_b: list[list[Obstacle]] = [[] for _ in specs]
    ev: list[list[object]] = [[] for _ in specs]
    ev_b: list[list[object]] = [[] for _ in specs]
    worst = 0.0
    k = 0
    while any(r.mission_active for r in scalar + batched):
        t = k * CONFIG.dt_s
        assert k < 40_000
        for i, r in enumerate(scalar):
            worlds[i] = [o for o in worlds[i] if o.alive(t)]
            out = r.step(worlds[i], t)
            worlds[i].extend(out.spawned)
            ev[i].extend(out.events)
        worlds_b = [[o for o in w if o.alive(t)] for w in worlds_b]
        for i, out in enumerate(group.step(worlds_b, t)):
            worlds_b[i].extend(out.spawned)
            ev_b[i].extend(out.events)
        for a, b in zip(scalar, batched, strict=True):
            xa, xb = a.true_state(), b.true_state()
            worst = max(worst, math.hypot(xa[0] - xb[0], xa[1] - xb[1]), abs(xa[2] - xb[2]))
        k += 1
    group.release()
    return worst, scalar, batched, ev, ev_b


@pytest.mark.parametrize("backend", BACKENDS)
def test_the_papers_four_scenarios_in_one_batch_are_the_scalar_runs(backend: str) -> None:
    worst, scalar, batched, ev, ev_b = run_side_by_side(
        [paper_mission(n) for n in (1, 2, 3, 4)], backend
    )
    assert worst <= 1e-9
    assert ev_b == ev
    lateness = [round(r.telemetry().lateness_s or 0.0, 2) for r in batched]
    assert lateness == [0.0, 0.0, 8.91, 18.93]
    assert [r.leg_results() for r in batched] == [r.leg_results() for r in scalar]
    assert [r.telemetry() for r in batched] == [r.telemetry() for r in scalar]


@pytest.mark.parametrize("backend", BACKENDS)
def test_robots_joining_at_different_periods_then_going_on_alone_match_their_twins(
    backend: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Robots stepped alone for different numbers of periods (their noise blocks part
    used, one still at its first period), then in a batch across block boundaries (its
    profile columns too few at first), then alone again: each stays its scalar twin, to
    the checkpoint."""
    monkeypatch.setattr(batch, "PHASES", 2)
    fab = load_map("open")
    starts = [Pose(10.0 + 3 * i, 10.0, 0.3 * i) for i in range(5)]
    twins = [RobotSim(p, fab, seed=i) for i, p in enumerate(starts)]
    robots = [RobotSim(p, fab, seed=i) for i, p in enumerate(starts)]
    for i, (a, b) in enumerate(zip(twins, robots, strict=True)):
        spec = MissionSpec(starts[i], (Waypoint(starts[i].x + 20, 30.0, 0.0, 40.0),))
        a.start_mission(spec, "m")
        b.start_mission(spec, "m")
        for k in range(i * 300):
            a.step((), k * 0.01)
            b.step((), k * 0.01)
    group = BatchedRobots(robots, backend)
    for k in range(1200, 2400):
        for a in twins:
            a.step((), k * 0.01)
        group.step(None, k * 0.01)
        got = np.array([r.true_state() for r in robots])
        np.testing.assert_allclose(got, [a.true_state() for a in twins], rtol=0, atol=1e-12)
    group.release()
    for k in range(2400, 3000):
        for a, b in zip(twins, robots, strict=True):
            a.step((), k * 0.01)
            b.step((), k * 0.01)
    for a, b in zip(twins, robots, strict=True):
        assert b.true_state() == pytest.approx(a.true_state(), abs=1e-9)
        assert math.hypot(b.pose().x - a.pose().x, b.pose().y - a.pose().y) <= 1e-9
        again = RobotSim.restore(b.checkpoint(), fab)
        twin = RobotSim.restore(a.checkpoint(), fab)
        for k in range(3000, 3100):
            again.step((), k * 0.01)
            twin.step((), k * 0.01)
        assert again.true_state() == pytest.approx(twin.true_state(), abs=1e-9)


def test_the_backend_is_chosen_by_argument_environment_or_what_is_installed(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    assert kernels("numpy").name == "numpy"
    assert kernels(environ={batch.BACKEND_ENV: "numpy"}).name == "numpy"
    with pytest.raises(ValueError, match="one of numpy, numba"):
        kernels("fortran")
    monkeypatch.setattr(batch, "numba_available", lambda: False)
    assert kernels(environ={}).name == "numpy"
    with pytest.raises(ValueError, match="needs numba"):
        kernels("numba")
    assert batch.warm("numpy") == "numpy"


def test_a_batch_shares_one_config() -> None:
    fab = load_map("open")
    a = RobotSim(Pose(1, 1, 0), fab)
    b = RobotSim(Pose(3, 1, 0), fab, SimConfig(dt_s=0.02))
    with pytest.raises(ValueError, match="another SimConfig"):
        BatchedRobots([a, b], "numpy")
