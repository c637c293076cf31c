"""The feedback-linearising controller, eq. (6), on a named reference."""

from __future__ import annotations

import math

import pytest

from sim import model
from sim.control import Controller, Line, Reference
from sim.params import ControllerParams, RobotParams
from sim.profiles import REC, min_time

ROBOT = RobotParams()


def test_on_the_reference_the_command_is_its_acceleration() -> None:
    ctl = Controller.from_params(ControllerParams(), ROBOT)
    ref = Reference(1.0, 2.0, 3.0, 0.5, 0.4, -0.2, 0.1, 0.3, 0.2, 0.05, 0.45)
    out = ctl.update(ref, (2.0, 3.0, 0.5, 0.4, -0.2, 0.1))
    assert out.accel == pytest.approx((0.3, 0.2, 0.05), abs=1e-12)
    # u = β_θ^† v: the plant turns the torques back into the commanded acceleration
    assert (model.beta(0.5, ROBOT) @ out.torques).tolist() == pytest.approx(list(out.accel))


def test_position_and_velocity_errors_pull_towards_the_reference() -> None:
    ctl = Controller.from_params(ControllerParams(poles=(-2 + 0j, -3 + 0j)), ROBOT)
    assert (ctl.a0, ctl.a1) == pytest.approx((6.0, 5.0))
    ref = Reference(0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    # 0.1 m behind in x, moving away at 0.2 m/s; heading error taken on the circle
    out = ctl.update(ref, (0.9, 0.0, 2 * math.pi - 0.01, -0.2, 0.0, 0.0))
    assert out.accel == pytest.approx((6.0 * 0.1 + 5.0 * 0.2, 0.0, 6.0 * 0.01), abs=1e-9)


def test_line_reference_follows_its_profile_and_turns_with_distance() -> None:
    prof = min_time(0.0, 0.0, 10.0, REC, 0.0)
    line = Line(1.0, 2.0, 0.6, 0.8, 10.0, 0.0, 1.0, prof)
    s, v, a = prof.at(3.0)
    ref = line.at(3.0)
    assert (ref.t_s, ref.x, ref.y, ref.speed_mps) == pytest.approx(
        (3.0, 1 + 0.6 * s, 2 + 0.8 * s, v)
    )
    assert (ref.vx, ref.vy, ref.ax, ref.ay) == pytest.approx((0.6 * v, 0.8 * v, 0.6 * a, 0.8 * a))
    assert (ref.theta, ref.omega, ref.alpha) == pytest.approx((s / 10, v / 10, a / 10))
    end = line.at(prof.t_end + 1.0)
    assert (end.x, end.y, end.theta, end.speed_mps) == pytest.approx((7.0, 10.0, 1.0, 0.0))
