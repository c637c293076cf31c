"""Parameters of the robot, its sensors, controller and navigator, with the paper's defaults."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from sim.pickling import fast_state
from sim.profiles import MAX, REC, Limits


@fast_state
@dataclass(frozen=True, slots=True)
class RobotParams:
    """The 4-MWMMR of the paper (section 5) and its chassis footprint."""

    mass_kg: float = 390.0  # m
    wheel_radius_m: float = 0.125  # R_w
    lx_m: float = 0.1825  # half the distance between the front wheels
    ly_m: float = 0.28  # half the distance between front and rear wheels
    iz_kgm2: float = 50.0  # I_z
    length_m: float = 0.80  # [m] chassis along the robot's x axis (wheelbase + a wheel)
    width_m: float = 0.55  # [m] chassis across it (track + wheel width)

    def validate(self) -> None:
        for name in ("mass_kg", "wheel_radius_m", "lx_m", "ly_m", "iz_kgm2", "length_m", "width_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(
                    f"robot parameter {name} must be positive and finite, got {value!r}"
                )


@fast_state
@dataclass(frozen=True, slots=True)
class SensorParams:
    """Noise of the outputs y = C X + w and the rate of the lasers."""

    sigma_xy_m: float = 0.01  # [m] positioning system, per axis
    sigma_theta_rad: float = 0.003  # [rad] gyroscope heading
    laser_hz: float = 10.0  # [Hz] scans of the four corner lasers (0.18 m of travel at v_max)
    laser_range_m: float = 6.0  # [m]
    laser_beams: int = 28  # per scanner over 270°: one beam every 10°, one straight sideways
    laser_sigma_m: float = 0.01  # [m] range noise


@fast_state
@dataclass(frozen=True, slots=True)
class ControllerParams:
    """Feedback linearisation with pole placement, eq. (6), n = 2, per output x, y, θ.

    The two poles of s² + a1 s + a0 for each output; they must have negative real parts
    and be real or a conjugate pair.
    """

    poles: tuple[complex, complex] = (-3.0 + 0j, -3.0 + 0j)
    accel_process_sigma: float = 0.05  # [m/s²] the estimator's model error

    def gains(self) -> tuple[float, float]:
        """(a0, a1): position and velocity gains."""
        p1, p2 = self.poles
        if p1.real >= 0 or p2.real >= 0:
            raise ValueError(f"controller poles must have negative real parts, got {self.poles}")
        if abs((p1 + p2).imag) > 1e-9 or abs((p1 * p2).imag) > 1e-9:
            raise ValueError(f"controller poles must be real or a conjugate pair, got {self.poles}")
        return (p1 * p2).real, -(p1 + p2).real


@fast_state
@dataclass(frozen=True, slots=True)
class NavParams:
    """Distances of the obstacle handling (paper section 3.3), in metres from the chassis."""

    detect_m: float = 5.0  # an unexpected hit this far ahead of the front triggers a stop
    protection_m: float = 0.6  # the robot stops with its front this far from the obstacle
    clearance_m: float = 0.3  # lateral room kept to the obstacle and the fixtures
    max_bypass_offset_m: float = 2.5  # farthest lateral offset of a bypass from the path
    corridor_margin_m: float = 0.15  # hits within half-width + this are "in the way"
    brake_mps2: float = 1.0  # hardest braking for an obstacle closer than the stop distance
    arrive_tol_m: float = 0.05  # a leg ends when the robot is this close to its waypoint
    map_tol_m: float = 0.08  # a laser hit this close to a known fixture is the fixture
    clear_s: float = 0.5  # [s] the way must be seen clear this long before the robot goes on


@fast_state
@dataclass(frozen=True, slots=True)
class SimConfig:
    """Everything a simulated robot needs, with the paper's values as defaults."""

    dt_s: float = 0.01  # [s] control period (100 Hz)
    robot: RobotParams = field(default_factory=RobotParams)
    sensors: SensorParams = field(default_factory=SensorParams)
    controller: ControllerParams = field(default_factory=ControllerParams)
    nav: NavParams = field(default_factory=NavParams)
    rec: Limits = REC
    max: Limits = MAX

    def validate(self) -> None:
        if not (math.isfinite(self.dt_s) and 0 < self.dt_s <= 0.1):
            raise ValueError(f"dt_s must be in (0, 0.1] s, got {self.dt_s!r}")
        self.robot.validate()
        self.rec.validate()
        self.max.validate()
        self.controller.gains()
