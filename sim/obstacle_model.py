"""The fab's obstacles as history knows them: per zone, how often one steps into a robot's
way (per metre travelled) and how long it stays there.

Each zone's model is a Bayesian update of a prior with the zone's own history:
- the rate [obstacles per metre] has a Gamma prior worth `Prior.metres` metres of travel at
  `Prior.rate_per_m`; after a zone's robots travelled L metres and met n obstacles there, it
  is Gamma(shape = rate·metres + n, rate = metres + L), mean (rate·metres + n) / (metres + L);
- the blocking time (how long an obstacle stays in the way after it steps in) is a mixture
  of the prior's log-normal, worth `Prior.weight` observations, and the zone's own observed
  blocking times (drawn as they were seen), in proportion.
A zone's history is *enough* once it outweighs the prior four to one in both (its weight is
0.8): with the paper's prior that is 800 m of travel and 12 observed waits.

The prior comes from the paper's scenarios: their obstacles per metre of route, and a
log-normal fitted to the three waits (10, 25 and 50 s).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from sim.params import NavParams
from sim.planning import plan_mission
from sim.scenarios import PAPER_WAIT_S, paper_mission
from sim.zones import Zone, ZoneGrid

ENOUGH_WEIGHT = 0.8
"""A zone's history is enough when it has this share of the weight, in rate and blocking."""

QUANTILE_DRAWS = 4000  # draws behind a zone's blocking-time quantiles (a fixed seed)


@dataclass(frozen=True, slots=True)
class Prior:
    """What a zone without history is believed to be like."""

    rate_per_m: float  # [1/m] obstacles per metre travelled
    metres: float  # [m] how much travel the rate is worth
    blocking_median_s: float  # [s] log-normal blocking time: median
    blocking_sigma: float  # its log standard deviation
    weight: float  # how many observations the blocking time is worth

    def __post_init__(self) -> None:
        for name in ("rate_per_m", "metres", "blocking_median_s", "blocking_sigma", "weight"):
            v = getattr(self, name)
            sure = name in ("metres", "weight") and v == math.inf  # a known distribution
            if not (sure or (math.isfinite(v) and v >= 0)):
                raise ValueError(f"prior {name} must be a finite number >= 0; got {v!r}")
        if self.blocking_median_s <= 0:
            raise ValueError("prior blocking_median_s must be positive")

    @classmethod
    def paper(cls) -> Prior:
        """From the paper's four scenarios: obstacles per metre of their route, and the
        log-normal through their waits."""
        obstacles = 0
        metres = 0.0
        for scenario in (1, 2, 3, 4):
            spec = paper_mission(scenario)
            obstacles += len(spec.disturbances)
            metres += sum(leg.distance_m for leg in plan_mission(spec).legs)
        logs = np.log(np.array(sorted(PAPER_WAIT_S.values()), dtype=float))
        return cls(
            rate_per_m=obstacles / metres,
            metres=200.0,
            blocking_median_s=float(np.exp(logs.mean())),
            blocking_sigma=float(logs.std(ddof=1)),
            weight=float(len(logs)),
        )

    def draw_blocking(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return self.blocking_median_s * np.exp(self.blocking_sigma * rng.standard_normal(n))


PAPER_PRIOR = Prior.paper()


@dataclass(frozen=True, slots=True)
class Sighting:
    """One obstacle a robot met, as the history tells it."""

    x: float  # [m] where the robot was when it saw it
    y: float
    action: str  # wait | bypass_left | bypass_right
    blocked_s: float | None = None
    """[s] how long it stayed in the way after it stepped in: known for a wait, None for a
    bypass (the robot went round before it left)."""


def blocking_of_wait(
    detected_s: float, cleared_s: float, stopped: bool, nav: NavParams | None = None
) -> float:
    """[s] how long an obstacle that was waited for stayed in the way: from its detection to
    the way seen clear, less the time the lasers must see it clear before the robot goes
    on (`NavParams.clear_s`) when the robot had come to rest."""
    nav = nav or NavParams()
    held = cleared_s - detected_s
    return max(0.0, held - nav.clear_s if stopped else held)


@dataclass(frozen=True, slots=True)
class ZoneModel:
    """One zone: its history and what the model makes of it."""

    zone: Zone
    prior: Prior
    metres: float = 0.0  # [m] travelled there by the robots of the history
    obstacles: int = 0  # obstacles met there
    blockings: tuple[float, ...] = ()  # [s] the blocking times observed there (waits)

    @property
    def rate_shape(self) -> float:
        return self.prior.rate_per_m * self.prior.metres + self.obstacles

    @property
    def rate_per_m(self) -> float:
        total = self.prior.metres + self.metres
        if total <= 0 or math.isinf(total):
            return self.prior.rate_per_m
        return self.rate_shape / total

    @property
    def rate_weight(self) -> float:
        """The history's share in the rate, 0 to 1."""
        total = self.prior.metres + self.metres
        return self.metres / total if total > 0 else 1.0

    @property
    def blocking_weight(self) -> float:
        """The history's share in the blocking time, 0 to 1."""
        total = self.prior.weight + len(self.blockings)
        return len(self.blockings) / total if total > 0 else 1.0

    @property
    def enough(self) -> bool:
        return min(self.rate_weight, self.blocking_weight) >= ENOUGH_WEIGHT

    def draw_rates(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """n draws of the zone's rate [1/m] from its Gamma posterior."""
        total = self.prior.metres + self.metres
        if math.isinf(total) or total <= 0:
            return np.full(n, self.rate_per_m)
        if self.rate_shape <= 0:
            return np.zeros(n)
        return rng.gamma(self.rate_shape, 1.0 / total, n)

    def draw_blocking(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """n draws [s] of the blocking time: the prior's log-normal or one of the observed
        times, in proportion to their weights."""
        if not self.blockings:
            return self.prior.draw_blocking(rng, n)
        seen = np.asarray(self.blockings, dtype=float)
        out = seen[rng.integers(0, len(seen), n)]
        if self.prior.weight > 0:
            from_prior = rng.random(n) >= self.blocking_weight
            out[from_prior] = self.prior.draw_blocking(rng, int(from_prior.sum()))
        return out

    def blocking_quantiles(self, qs: Sequence[float] = (0.5, 0.9)) -> list[float]:
        rng = np.random.default_rng(0)
        return [float(v) for v in np.quantile(self.draw_blocking(rng, QUANTILE_DRAWS), qs)]


@dataclass(slots=True)
class ObstacleModel:
    """Every zone of a map, each with its history (or none) on top of one prior."""

    grid: ZoneGrid
    prior: Prior = PAPER_PRIOR
    _zones: dict[str, ZoneModel] = field(default_factory=dict)

    @classmethod
    def learn(
        cls,
        grid: ZoneGrid,
        travelled: Mapping[str, float],
        sightings: Iterable[Sighting],
        prior: Prior = PAPER_PRIOR,
    ) -> ObstacleModel:
        """The model after robots travelled `travelled[zone]` metres and met `sightings`."""
        metres = {z: float(m) for z, m in travelled.items() if m > 0}
        counts: dict[str, int] = {}
        blockings: dict[str, list[float]] = {}
        for s in sightings:
            zone = grid.zone_at(s.x, s.y)
            counts[zone] = counts.get(zone, 0) + 1
            if s.blocked_s is not None and math.isfinite(s.blocked_s) and s.blocked_s >= 0:
                blockings.setdefault(zone, []).append(s.blocked_s)
        model = cls(grid, prior)
        for zone in set(metres) | set(counts):
            model._zones[zone] = ZoneModel(
                grid.zone(zone),
                prior,
                metres.get(zone, 0.0),
                counts.get(zone, 0),
                tuple(blockings.get(zone, ())),
            )
        return model

    @classmethod
    def known(
        cls,
        grid: ZoneGrid,
        rate_per_m: float | Mapping[str, float],
        blocking_median_s: float,
        blocking_sigma: float,
    ) -> ObstacleModel:
        """A model that is sure of its every zone: a known rate (one for all zones, or one
        per zone, 0 for a zone not named) and the same known log-normal blocking time (for
        a forecast checked against that very distribution)."""

        def sure(rate: float) -> Prior:
            return Prior(rate, math.inf, blocking_median_s, blocking_sigma, math.inf)

        if not isinstance(rate_per_m, Mapping):
            return cls(grid, sure(rate_per_m))
        model = cls(grid, sure(0.0))
        for zone, rate in rate_per_m.items():
            model._zones[zone] = ZoneModel(grid.zone(zone), sure(rate))
        return model

    @classmethod
    def of_zones(cls, grid: ZoneGrid, prior: Prior, zones: Iterable[ZoneModel]) -> ObstacleModel:
        """The model of zones already built (one kept up to date zone by zone)."""
        return cls(grid, prior, {z.zone.id: z for z in zones})

    def of(self, zone: str) -> ZoneModel:
        found = self._zones.get(zone)
        return found if found is not None else ZoneModel(self.grid.zone(zone), self.prior)

    def with_history(self) -> list[ZoneModel]:
        """The zones with any history, by id."""
        return [self._zones[z] for z in sorted(self._zones)]

    def all(self) -> list[ZoneModel]:
        """Every zone of the grid, row by row."""
        return [self.of(z.id) for z in self.grid.zones()]
