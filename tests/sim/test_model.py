"""The plant of eq. (1)-(5): analytic cases, the pseudo-inverse, the integrator."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim import model
from sim.params import RobotParams

P = RobotParams()
angles = st.floats(-math.pi, math.pi)
accs = st.floats(-2.0, 2.0)


@settings(max_examples=100, deadline=None)
@given(theta=angles, ax=accs, ay=accs, alpha=accs)
def test_pseudo_inverse_is_exact(theta: float, ax: float, ay: float, alpha: float) -> None:
    b = model.beta(theta, P)
    u = np.array(model.torques_for(ax, ay, alpha, theta, P))
    assert b @ u == pytest.approx([ax, ay, alpha], abs=1e-12)
    assert u == pytest.approx(np.linalg.pinv(b) @ [ax, ay, alpha], abs=1e-9)


def test_b_theta_matches_eq5_through_the_rotation() -> None:
    u = (3.0, -1.0, 2.0, 0.5)
    for theta in (0.0, 0.4, -2.0):
        axb, ayb, alpha = model.body_accelerations(u, P)
        c, s = math.cos(theta), math.sin(theta)
        assert model.beta(theta, P) @ np.array(u) == pytest.approx(
            [c * axb - s * ayb, s * axb + c * ayb, alpha]
        )


def test_constant_heading_is_an_exact_double_integrator() -> None:
    u = model.torques_for(0.3, -0.2, 0.0, 0.5, P)
    x: model.State = (1.0, 2.0, 0.5, 0.1, 0.0, 0.0)
    dt, n = 0.01, 500
    for _ in range(n):
        x = model.step(x, u, dt, P)
    t = dt * n
    assert x[0] == pytest.approx(1.0 + 0.1 * t + 0.5 * 0.3 * t * t, abs=1e-9)
    assert x[1] == pytest.approx(2.0 - 0.5 * 0.2 * t * t, abs=1e-9)
    assert x[3] == pytest.approx(0.1 + 0.3 * t, abs=1e-9)
    assert x[2] == pytest.approx(0.5, abs=1e-12)


def test_rotating_body_against_the_closed_form() -> None:
    """Constant yaw rate ω and constant body-frame acceleration a_b: the world velocity is
    v(t) = v0 + (1/ω) [[sin ωt, cos ωt - 1], [1 - cos ωt, sin ωt]] a_b (θ0 = 0)."""
    w = 0.8
    u = model.torques_for(0.4, 0.1, 0.0, 0.0, P)  # body accelerations at θ = 0
    axb, ayb, _ = model.body_accelerations(u, P)
    x: model.State = (0.0, 0.0, 0.0, 0.0, 0.0, w)
    dt, n = 0.01, 400
    for _ in range(n):
        x = model.step(x, u, dt, P)
    t = dt * n
    sn, cs = math.sin(w * t), math.cos(w * t)
    vx = (sn * axb + (cs - 1) * ayb) / w
    vy = ((1 - cs) * axb + sn * ayb) / w
    px = ((1 - cs) * axb + (sn - w * t) * ayb) / (w * w)
    py = ((w * t - sn) * axb + (1 - cs) * ayb) / (w * w)
    assert (x[3], x[4]) == pytest.approx((vx, vy), abs=1e-9)
    assert (x[0], x[1]) == pytest.approx((px, py), abs=1e-8)
    assert x[2] == pytest.approx(w * t, abs=1e-12)


@settings(max_examples=50, deadline=None)
@given(
    th=angles,
    w=st.floats(-1.0, 1.0),
    tau=st.lists(st.floats(-20, 20), min_size=4, max_size=4),
)
def test_integrator_agrees_with_generic_rk4(th: float, w: float, tau: list[float]) -> None:
    x: model.State = (0.0, 0.0, th, 0.2, -0.1, w)
    u = (tau[0], tau[1], tau[2], tau[3])
    a = model.step(x, u, 0.01, P)
    b = model.step_rk4(x, u, 0.01, P)
    assert a == pytest.approx(b, abs=1e-10)
