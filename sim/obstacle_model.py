"""The fab's obstacles as history knows them: per zone, how often one steps into a robot's
way (per metre of exposure: where and when a robot could have met one) and how long it
stays there.

The model is hierarchical (empirical Bayes, `sim.obstacle_pooling`), with no threshold:
- the rate [obstacles per metre] of zone i is Gamma(β·m_i + n_i, β + E_i) after an
  exposure of E_i metres with n_i obstacles met; its prior mean m_i blends the population
  mean μ with the neighbouring zones' history (worth τ metres against it); μ, β and τ are
  fitted to all the zones' history (their marginal likelihood), so the prior's strength β
  comes from how much the zones differ;
- the blocking time (how long an obstacle stays in the way after it steps in) is a mixture
  of the zone's own law (`sim.blocking`: waits seen whole, bypasses only known longer), in
  the share k/(k + k0) of its k observations, and the fab's (every zone's, with the
  anchor's log-normal worth `Prior.anchor_weight` of them); k0 comes from how much the
  zones' levels differ against the spread within one.
The anchor, what a fab without history is believed to be like, is the paper's: its
scenarios' obstacles per metre of route, and a log-normal fitted to its three waits
(10, 25 and 50 s).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import lru_cache

import numpy as np

from sim.blocking import BlockingLaw, lognormal_above, lognormal_survival
from sim.obstacle_pooling import RateHyper, blocking_k0, fit_rates, neighbour_sums
from sim.params import NavParams
from sim.planning import plan_mission
from sim.scenarios import PAPER_WAIT_S, paper_mission
from sim.zones import Zone, ZoneGrid

ENOUGH_WEIGHT = 0.8
"""A zone's history is called enough (`ZoneModel.enough`, shown, never switched on) once it
has this share of the weight in its rate and its blocking time, against its prior."""

QUANTILE_DRAWS = 4000  # draws behind a zone's blocking-time quantiles (a fixed seed)


@dataclass(frozen=True, slots=True)
class Prior:
    """What a zone without history is believed to be like: the anchor (the paper's), or the
    population fitted to a fab's history."""

    rate_per_m: float  # [1/m] obstacles per metre of exposure
    metres: float  # [m] how much travel the rate is worth (β)
    blocking_median_s: float  # [s] the anchor's log-normal blocking time: median
    blocking_sigma: float  # its log standard deviation
    weight: float  # how many observed waits the blocking time is worth (k0)
    neighbour_m: float = math.inf
    """[m] how much travel the rate is worth against the neighbouring zones' history (τ;
    inf: the neighbours do not move a zone's prior)."""
    blockings: tuple[float, ...] = ()
    """[s] the fab's blocking times seen whole (waits), every zone's."""
    longer: tuple[float, ...] = ()
    """[s] the fab's blocking times only known to be longer than this (bypasses)."""
    anchor_weight: float = 3.0
    """How many of the fab's observed blocking times the anchor's log-normal is worth."""
    law: BlockingLaw | None = field(default=None, compare=False, repr=False)
    """The Kaplan-Meier law of `blockings` and `longer` (None: the log-normal alone)."""

    def __post_init__(self) -> None:
        for name in (
            "rate_per_m", "metres", "blocking_median_s", "blocking_sigma", "weight",
            "neighbour_m", "anchor_weight",
        ):  # fmt: skip
            v = getattr(self, name)
            sure = name in ("metres", "weight", "neighbour_m") and v == math.inf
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
            anchor_weight=float(len(logs)),
        )

    @property
    def lognormal_share(self) -> float:
        """The anchor's log-normal's share in the fab's blocking time, 0 to 1."""
        total = self.anchor_weight + len(self.blockings) + len(self.longer)
        return self.anchor_weight / total if total > 0 else 1.0

    def draw_lognormal(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """n draws [s] of the anchor's log-normal blocking time."""
        return self.blocking_median_s * np.exp(self.blocking_sigma * rng.standard_normal(n))

    def draw_blocking(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """n draws [s] of the fab's blocking time: its Kaplan-Meier law (beyond the times
        seen, the log-normal), or the anchor's log-normal, in proportion."""
        out = self.draw_lognormal(rng, n)
        if self.law is not None:
            observed = rng.random(n) >= self.lognormal_share
            out[observed] = self.law.draw(rng, int(observed.sum()), self.draw_lognormal)
        return out

    def lognormal_survival(self, t_s: np.ndarray) -> np.ndarray:
        """P(the anchor's log-normal blocking time > t) at each of `t_s` [s]."""
        return lognormal_survival(t_s, self.blocking_median_s, self.blocking_sigma)

    def lognormal_above(self, rng: np.random.Generator, bounds_s: np.ndarray) -> np.ndarray:
        """One draw [s] of the anchor's log-normal beyond each of `bounds_s` [s]."""
        return lognormal_above(rng, bounds_s, self.blocking_median_s, self.blocking_sigma)

    def blocking_survival(self, t_s: np.ndarray) -> np.ndarray:
        """P(the fab's blocking time > t) at each of `t_s` [s] (`draw_blocking`'s law)."""
        t = np.asarray(t_s, dtype=float)
        out = self.lognormal_survival(t)
        if self.law is None:
            return out
        law = self.law
        seen = np.array([law.survival(float(x), self.lognormal_survival) for x in t])
        return np.asarray(self.lognormal_share * out + (1 - self.lognormal_share) * seen)

    def draw_blocking_above(self, rng: np.random.Generator, bounds_s: np.ndarray) -> np.ndarray:
        """One draw [s] of the fab's blocking time beyond each of `bounds_s` [s]: its law
        given that it is longer (the log-normal and the Kaplan-Meier law each in
        proportion to its share and its probability of lasting that long)."""
        b = np.asarray(bounds_s, dtype=float)
        if self.law is None:
            return self.lognormal_above(rng, b)
        out = np.empty(len(b))
        for bound in np.unique(b):
            at = np.flatnonzero(b == bound)
            lognormal = self.lognormal_share * float(self.lognormal_survival(np.array([bound]))[0])
            seen = (1 - self.lognormal_share) * self.law.survival(bound, self.lognormal_survival)
            total = lognormal + seen
            from_law = rng.random(len(at)) < (seen / total if total > 0 else 0.0)
            k = int(from_law.sum())
            out[at[~from_law]] = self.lognormal_above(rng, np.full(len(at) - k, bound))
            out[at[from_law]] = self.law.draw_above(
                rng, k, bound, self.lognormal_survival, self.lognormal_above
            )
        return out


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
    longer_s: float | None = None
    """[s] for a bypass: how long it was known to stay (from its detection until the robot,
    at rest before it, turned aside); its blocking time is longer."""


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
    metres: float = 0.0  # [m] exposure there: where the robots of the history could meet one
    obstacles: int = 0  # obstacles met there
    blockings: tuple[float, ...] = ()  # [s] the blocking times seen whole there (waits)
    prior_rate_per_m: float | None = None
    """[1/m] the zone's prior mean rate, its neighbours' history in it (None: the prior's)."""
    longer: tuple[float, ...] = ()  # [s] blocking times only known to be longer (bypasses)
    law: BlockingLaw | None = field(default=None, compare=False, repr=False)
    """The Kaplan-Meier law of the zone's own `blockings` and `longer`."""

    @property
    def rate_shape(self) -> float:
        m = self.prior.rate_per_m if self.prior_rate_per_m is None else self.prior_rate_per_m
        return m * self.prior.metres + self.obstacles

    @property
    def rate_per_m(self) -> float:
        """[1/m] the posterior mean rate."""
        total = self.prior.metres + self.metres
        if total <= 0 or math.isinf(total):
            return self.prior.rate_per_m if self.prior_rate_per_m is None else self.prior_rate_per_m
        return self.rate_shape / total

    @property
    def rate_weight(self) -> float:
        """The zone's own history's share in its rate, 0 to 1."""
        total = self.prior.metres + self.metres
        return self.metres / total if total > 0 else 1.0

    @property
    def blocking_weight(self) -> float:
        """The zone's own history's share in its blocking time, 0 to 1."""
        k = len(self.blockings) + len(self.longer)
        total = self.prior.weight + k
        return k / total if total > 0 else 1.0

    @property
    def enough(self) -> bool:
        """The zone's own history outweighs its prior `ENOUGH_WEIGHT` to the rest in both
        (shown; the blend itself is smooth)."""
        return min(self.rate_weight, self.blocking_weight) >= ENOUGH_WEIGHT

    def draw_rates(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """n draws of the zone's rate [1/m] from its Gamma posterior."""
        total = self.prior.metres + self.metres
        if math.isinf(total) or total <= 0:
            return np.full(n, self.rate_per_m)
        if self.rate_shape <= 0:
            return np.zeros(n)
        return rng.gamma(self.rate_shape, 1.0 / total, n)

    def _own_law(self) -> BlockingLaw | None:
        if self.law is None and (self.blockings or self.longer):
            return BlockingLaw.of(self.blockings, self.longer)
        return self.law

    def draw_blocking_after(self, rng: np.random.Generator, n: int, elapsed_s: float) -> np.ndarray:
        """n draws [s] of the blocking time of an obstacle that has stood `elapsed_s` [s]
        in the way already: `draw_blocking`'s law given that it is longer, each of its
        parts (the zone's own law, the fab's) in proportion to its weight and its
        probability of lasting that long."""
        elapsed = max(float(elapsed_s), 0.0)
        law = self._own_law()
        if law is None:
            return self.prior.draw_blocking_above(rng, np.full(n, elapsed))
        own = self.blocking_weight * law.survival(elapsed, self.prior.blocking_survival)
        fab = (1 - self.blocking_weight) * float(
            self.prior.blocking_survival(np.array([elapsed]))[0]
        )
        total = own + fab
        if total <= 0:  # beyond all the law knows: the anchor's tail alone
            return self.prior.lognormal_above(rng, np.full(n, elapsed))
        from_own = rng.random(n) < own / total
        k = int(from_own.sum())
        out = np.empty(n)
        out[~from_own] = self.prior.draw_blocking_above(rng, np.full(n - k, elapsed))
        out[from_own] = law.draw_above(
            rng, k, elapsed, self.prior.blocking_survival, self.prior.draw_blocking_above
        )
        return out

    def draw_blocking(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """n draws [s] of the blocking time: the zone's own Kaplan-Meier law (beyond the
        times it saw, the fab's), or the fab's (`Prior.draw_blocking`), in proportion to
        their weights."""
        law = self._own_law()
        if law is None:
            return self.prior.draw_blocking(rng, n)
        own = rng.random(n) < self.blocking_weight
        out = self.prior.draw_blocking(rng, n)
        out[own] = law.draw(rng, int(own.sum()), self.prior.draw_blocking)
        return out

    def blocking_quantiles(self, qs: Sequence[float] = (0.5, 0.9)) -> list[float]:
        rng = np.random.default_rng(0)
        return [float(v) for v in np.quantile(self.draw_blocking(rng, QUANTILE_DRAWS), qs)]


@dataclass(frozen=True, slots=True)
class History:
    """What the completed missions told, zone by zone: the model's data."""

    metres: Mapping[str, float]  # [m] exposure
    obstacles: Mapping[str, int]
    blockings: Mapping[str, Sequence[float]]  # [s] blocking times seen whole (waits)
    longer: Mapping[str, Sequence[float]] = field(default_factory=dict)
    """[s] blocking times only known to be longer than these (bypasses)."""

    @classmethod
    def of(
        cls, grid: ZoneGrid, travelled: Mapping[str, float], sightings: Iterable[Sighting]
    ) -> History:
        """The history of exposures `travelled[zone]` [m] and the obstacles `sightings`."""
        counts: dict[str, int] = {}
        blockings: dict[str, list[float]] = {}
        longer: dict[str, list[float]] = {}
        for s in sightings:
            zone = grid.zone_at(s.x, s.y)
            counts[zone] = counts.get(zone, 0) + 1
            if s.blocked_s is not None and math.isfinite(s.blocked_s) and s.blocked_s >= 0:
                blockings.setdefault(zone, []).append(s.blocked_s)
            elif s.longer_s is not None and math.isfinite(s.longer_s) and s.longer_s >= 0:
                longer.setdefault(zone, []).append(s.longer_s)
        metres = {z: float(m) for z, m in travelled.items() if m > 0}
        return cls(metres, counts, blockings, longer)

    @property
    def zones(self) -> set[str]:
        return set(self.metres) | set(self.obstacles)


@dataclass(slots=True)
class ObstacleModel:
    """Every zone of a map, each with its history (or none) on top of one prior."""

    grid: ZoneGrid
    prior: Prior = PAPER_PRIOR
    _zones: dict[str, ZoneModel] = field(default_factory=dict)
    _prior_means: dict[str, float] = field(default_factory=dict)  # [1/m] zones without history

    @classmethod
    def learn(
        cls,
        grid: ZoneGrid,
        travelled: Mapping[str, float],
        sightings: Iterable[Sighting],
        prior: Prior = PAPER_PRIOR,
    ) -> ObstacleModel:
        """The model after robots had an exposure of `travelled[zone]` metres and met
        `sightings`, anchored on `prior`."""
        return cls.of_history(grid, History.of(grid, travelled, sightings), prior)

    @classmethod
    def of_history(
        cls,
        grid: ZoneGrid,
        history: History,
        anchor: Prior = PAPER_PRIOR,
        rates: RateHyper | None = None,
    ) -> ObstacleModel:
        """The hierarchical model of `history`: the population fitted to every zone's
        history (`obstacle_pooling`; `rates`: the rates' level fitted before, kept), then
        each zone's posterior."""
        if math.isinf(anchor.metres):  # a known distribution: nothing to learn
            fitted = anchor
        else:
            hyper = rates or fit_rates(
                grid, history.metres, history.obstacles, anchor.rate_per_m, anchor.metres
            )
            seen = tuple(float(b) for z in sorted(history.blockings) for b in history.blockings[z])
            longer = tuple(float(b) for z in sorted(history.longer) for b in history.longer[z])
            # zones with bypasses saw only their short blocking times whole: left out of k0
            whole = {z: b for z, b in history.blockings.items() if not history.longer.get(z)}
            fitted = replace(
                anchor,
                rate_per_m=hyper.mu_per_m,
                metres=hyper.beta_m,
                neighbour_m=hyper.tau_m,
                weight=blocking_k0(whole, anchor.weight),
                blockings=seen,
                longer=longer,
                law=BlockingLaw.of(seen, longer) if seen or longer else None,
            )
        model = cls(grid, fitted)
        if math.isinf(fitted.neighbour_m):
            means: dict[str, float] = {}
        else:
            every = [z.id for z in _zones_of(grid)]
            n_nb, e_nb = neighbour_sums(grid, every, history.obstacles, history.metres)
            m = RateHyper.of(fitted).prior_means(n_nb, e_nb)
            means = {z: float(v) for z, v, e in zip(every, m, e_nb, strict=True) if e > 0}
        model._prior_means = means
        by_id = {z.id: z for z in _zones_of(grid)}
        for zone in history.zones:
            blockings = tuple(history.blockings.get(zone, ()))
            longer = tuple(history.longer.get(zone, ()))
            model._zones[zone] = ZoneModel(
                by_id[zone] if zone in by_id else grid.zone(zone),
                fitted,
                history.metres.get(zone, 0.0),
                history.obstacles.get(zone, 0),
                blockings,
                means.get(zone),
                longer,
            )  # its blocking law is built when first asked for (`of`)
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

    def of(self, zone: str) -> ZoneModel:
        found = self._zones.get(zone)
        if found is not None:
            if found.law is None and (found.blockings or found.longer):
                found = replace(found, law=BlockingLaw.of(found.blockings, found.longer))
                self._zones[zone] = found  # the same zone, its law built once
            return found
        return ZoneModel(
            self.grid.zone(zone), self.prior, prior_rate_per_m=self._prior_means.get(zone)
        )

    def with_history(self) -> list[ZoneModel]:
        """The zones with any history, by id."""
        return [self.of(z) for z in sorted(self._zones)]

    def all(self) -> list[ZoneModel]:
        """Every zone of the grid, row by row."""
        return [self.of(z.id) for z in _zones_of(self.grid)]


@lru_cache(maxsize=16)
def _zones_of(grid: ZoneGrid) -> tuple[Zone, ...]:
    """Every zone of `grid`, row by row (built once per grid)."""
    return tuple(grid.zones())
