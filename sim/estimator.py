"""State estimation from the noisy outputs y = C X + w: a Kalman filter on the model.

With u known (the controller's commanded input) the model is, per output, a double
integrator driven by the commanded acceleration v = β_θ u, so the six-state filter is
exactly three decoupled two-state filters [p, ṗ]. x and y share their noise model and
therefore their covariance. Velocities are never measured: the filter estimates them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(slots=True)
class AxisFilter:
    """A [position, velocity] Kalman filter with acceleration input.

    P = [[p00, p01], [p01, p11]].
    """

    p00: float
    p01: float
    p11: float
    q: float  # [(unit/s²)²] variance of the acceleration the model does not know
    r: float  # [unit²] variance of the position measurement

    def predict(self, dt: float) -> None:
        q, dt2 = self.q, dt * dt
        p00 = self.p00 + 2 * dt * self.p01 + dt2 * self.p11 + q * dt2 * dt2 / 4
        p01 = self.p01 + dt * self.p11 + q * dt2 * dt / 2
        self.p00, self.p01, self.p11 = p00, p01, self.p11 + q * dt2

    def gain(self) -> tuple[float, float]:
        """The Kalman gain for a position measurement, and update of P."""
        s = self.p00 + self.r
        k0, k1 = self.p00 / s, self.p01 / s
        self.p11 -= k1 * self.p01
        self.p01 -= k0 * self.p01
        self.p00 -= k0 * self.p00
        return k0, k1


@dataclass(slots=True)
class Estimator:
    """The estimate X̂ = [x, y, θ, ẋ, ẏ, θ̇] and its filters."""

    x: list[float]
    xy: AxisFilter
    th: AxisFilter

    @classmethod
    def start(
        cls,
        pose: tuple[float, float, float],
        sigma_xy_m: float,
        sigma_theta_rad: float,
        accel_sigma: float,
    ) -> Estimator:
        """At rest at `pose`, known to the sensors' accuracy."""
        r_xy, r_th = sigma_xy_m**2, sigma_theta_rad**2
        return cls(
            x=[pose[0], pose[1], pose[2], 0.0, 0.0, 0.0],
            xy=AxisFilter(p00=r_xy, p01=0.0, p11=1e-4, q=accel_sigma**2, r=r_xy),
            th=AxisFilter(p00=r_th, p01=0.0, p11=1e-4, q=(accel_sigma / 2) ** 2, r=r_th),
        )

    def step(
        self, acc_cmd: tuple[float, float, float], y: tuple[float, float, float], dt: float
    ) -> None:
        """Predict over `dt` with the commanded world-frame acceleration, then correct with
        the measurement y = (x, y, θ)."""
        x = self.x
        half = 0.5 * dt * dt
        ax, ay, ath = acc_cmd
        px = x[0] + dt * x[3] + half * ax
        py = x[1] + dt * x[4] + half * ay
        pth = x[2] + dt * x[5] + half * ath
        vx, vy, vth = x[3] + dt * ax, x[4] + dt * ay, x[5] + dt * ath
        self.xy.predict(dt)
        self.th.predict(dt)
        k0, k1 = self.xy.gain()
        kt0, kt1 = self.th.gain()
        ix, iy = y[0] - px, y[1] - py
        ith = y[2] - pth
        if not -math.pi < ith <= math.pi:  # heading: innovate on the circle
            ith = math.atan2(math.sin(ith), math.cos(ith))
        x[0], x[1], x[2] = px + k0 * ix, py + k0 * iy, pth + kt0 * ith
        x[3], x[4], x[5] = vx + k1 * ix, vy + k1 * iy, vth + kt1 * ith
