"""The Kalman filter: velocities it never measures converge, noise is filtered."""

from __future__ import annotations

import math

import numpy as np

from sim.estimator import Estimator


def test_estimate_converges_from_a_wrong_velocity_and_filters_noise() -> None:
    rng = np.random.default_rng(7)
    sigma = 0.01
    est = Estimator.start((0.0, 0.0, 0.0), sigma, 0.003, 0.05)
    est.x[3] = 0.5  # a wrong initial velocity guess
    dt = 0.01
    true = [0.0, 0.0, 0.0, 0.2, -0.1, 0.05]
    acc = (0.1, 0.0, 0.0)
    pos_err, vel_err = [], []
    for k in range(3000):
        for i in range(3):
            true[i] += dt * true[i + 3] + 0.5 * dt * dt * acc[i]
            true[i + 3] += dt * acc[i]
        y = (
            true[0] + rng.normal(0, sigma),
            true[1] + rng.normal(0, sigma),
            true[2] + rng.normal(0, 0.003),
        )
        est.step(acc, y, dt)
        if k > 1000:
            pos_err.append(math.hypot(est.x[0] - true[0], est.x[1] - true[1]))
            vel_err.append(math.hypot(est.x[3] - true[3], est.x[4] - true[4]))
    assert max(vel_err) < 0.03  # converged from 0.3 m/s off
    rms = math.sqrt(sum(e * e for e in pos_err) / len(pos_err))
    assert rms < sigma  # better than a raw measurement
    assert abs(est.x[5] - true[5]) < 0.02


def test_heading_innovation_wraps_around_pi() -> None:
    est = Estimator.start((0.0, 0.0, math.pi - 0.01), 0.01, 0.003, 0.05)
    for _ in range(200):
        est.step((0.0, 0.0, 0.0), (0.0, 0.0, -math.pi + 0.01), 0.01)
    err = math.atan2(math.sin(est.x[2] - (-math.pi + 0.01)), math.cos(est.x[2] - (-math.pi + 0.01)))
    assert abs(err) < 1e-3
