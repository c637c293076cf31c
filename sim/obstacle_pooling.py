"""The population level of the obstacle model: what the zones, taken together, say a zone is
like (empirical Bayes).

- **Rates.** Zone i met n_i obstacles in an exposure of E_i metres; its rate λ_i is
  Gamma with mean m_i and shape β·m_i (rate β [m]: the prior is worth β metres of travel),
  and n_i is Poisson(λ_i·E_i). The prior mean leans on the neighbours (the up to 8 zones
  around it): m_i = (μ·τ + N_i) / (τ + L_i), where N_i and L_i are the neighbours' obstacles
  and exposure, and τ [m] how much travel the population mean μ is worth against them.
  (μ, β, τ) maximise the zones' marginal likelihood (each n_i negative binomial given
  m_i, β, E_i), with weak log-normal hyperpriors centred on an anchor (the paper's prior)
  so that a fab with little history stays near it.
- **Blocking times.** The log blocking times of a zone spread about the zone's own level,
  and the levels about the fab's: a one-way random-effects split of their variance (by
  moments) gives how many of its own observations a zone needs to outweigh the fab's
  blocking times, `k0` = within variance / between variance.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from sim.zones import ZoneGrid, parse_zone_id

LOG_SD = 2.0
"""Hyperpriors: log μ, log β and log τ are normal about the anchor's, standard deviation
2 (a factor 7.4 either way): weak against a fab's history, firm against none."""
TAU_ANCHOR_M = 200.0  # [m] the anchor's worth of the population mean against the neighbours
BETA_BOUNDS_M = (1.0, 1e6)  # [m] the prior's strength is searched within these
TAU_BOUNDS_M = (1.0, 1e7)  # [m]
MU_SPAN = 4.0  # log μ is searched this far either side of the pooled rate's log
COARSE = (9, 9, 5)  # points of the coarse grid in log μ, log β, log τ
MIN_BLOCKING_ZONES = 3  # zones with two waits or more before k0 is estimated
K0_BOUNDS = (1.0, 1e6)  # observations


class _HasRates(Protocol):
    @property
    def rate_per_m(self) -> float: ...
    @property
    def metres(self) -> float: ...
    @property
    def neighbour_m(self) -> float: ...


@dataclass(frozen=True, slots=True)
class RateHyper:
    """The fitted population of zone rates."""

    mu_per_m: float  # [1/m] the population mean rate
    beta_m: float  # [m] how much travel a zone's prior is worth
    tau_m: float  # [m] how much travel μ is worth against the neighbours' history

    @classmethod
    def of(cls, prior: _HasRates) -> RateHyper:
        """The rates' level of a fitted prior (`sim.obstacle_model.Prior`)."""
        return cls(prior.rate_per_m, prior.metres, prior.neighbour_m)

    def prior_means(self, neighbour_obstacles: np.ndarray, neighbour_m: np.ndarray) -> np.ndarray:
        """[1/m] each zone's prior mean from its neighbours' obstacles and exposure [m]."""
        out: np.ndarray = (self.mu_per_m * self.tau_m + neighbour_obstacles) / (
            self.tau_m + neighbour_m
        )
        return out


def _lgamma(x: np.ndarray) -> np.ndarray:
    """log Γ(x) for 0 < x < 1e40, elementwise: Stirling's series at x + 6, less the log of
    x (x + 1) ... (x + 5) (error < 1e-10)."""
    x = np.asarray(x, dtype=float)
    z = x + 6.0
    product = x * (x + 1.0) * (x + 2.0) * (x + 3.0) * (x + 4.0) * (x + 5.0)
    inv = 1.0 / z
    inv2 = inv * inv
    series = inv * (1 / 12 - inv2 * (1 / 360 - inv2 * (1 / 1260 - inv2 / 1680)))
    out: np.ndarray = (
        (z - 0.5) * np.log(z) - z + 0.5 * math.log(2 * math.pi) + series - np.log(product)
    )
    return out


def neighbour_sums(
    grid: ZoneGrid,
    zones: Sequence[str],
    obstacles: Mapping[str, float],
    metres: Mapping[str, float],
) -> tuple[np.ndarray, np.ndarray]:
    """For each of `zones`: the obstacles and exposure [m] of the up to 8 zones around it."""
    sums = []
    for values in (obstacles, metres):
        cells = np.zeros((grid.rows + 2, grid.cols + 2))  # a border of empty cells
        for z, v in values.items():
            col, row = parse_zone_id(z)
            cells[row + 1, col + 1] += v
        around = (
            sum(
                cells[1 + dr : grid.rows + 1 + dr, 1 + dc : grid.cols + 1 + dc]
                for dr in (-1, 0, 1)
                for dc in (-1, 0, 1)
            )
            - cells[1:-1, 1:-1]
        )
        sums.append(around)
    where = [parse_zone_id(z) for z in zones]
    rows = np.array([r for _, r in where], dtype=int)
    cols = np.array([c for c, _ in where], dtype=int)
    return sums[0][rows, cols], sums[1][rows, cols]


def _objective(
    theta: np.ndarray,
    n: np.ndarray,
    e: np.ndarray,
    n_nb: np.ndarray,
    e_nb: np.ndarray,
    anchor: np.ndarray,
) -> np.ndarray:
    """The log marginal likelihood of the zones plus the log hyperpriors, for each row of
    `theta` = (log μ, log β, log τ), (K, 3)."""
    mu, beta, tau = (np.exp(theta[:, k : k + 1]) for k in range(3))
    m = (mu * tau + n_nb[None, :]) / (tau + e_nb[None, :])
    a = beta * m
    ll = (
        _lgamma(n[None, :] + a)
        - _lgamma(a)
        + a * np.log(beta / (beta + e[None, :]))
        + n[None, :] * np.log(e[None, :] / (beta + e[None, :]))
    )
    prior = -0.5 * (((theta - anchor[None, :]) / LOG_SD) ** 2).sum(axis=1)
    out: np.ndarray = ll.sum(axis=1) + prior
    return out


def fit_rates(
    grid: ZoneGrid,
    metres: Mapping[str, float],
    obstacles: Mapping[str, float],
    anchor_rate_per_m: float,
    anchor_beta_m: float,
) -> RateHyper:
    """(μ, β, τ) from the zones' exposure [m] and obstacles, anchored on a prior rate [1/m]
    worth `anchor_beta_m` metres: a coarse grid in log space, then a pattern search on
    the 27 points around the best, to 1 % in each."""
    zones = sorted(z for z, m in metres.items() if m > 0)
    anchor = np.log([max(anchor_rate_per_m, 1e-9), anchor_beta_m, TAU_ANCHOR_M])
    if not zones:
        return RateHyper(anchor_rate_per_m, anchor_beta_m, TAU_ANCHOR_M)
    e = np.array([metres[z] for z in zones])
    n = np.array([float(obstacles.get(z, 0.0)) for z in zones])
    n_nb, e_nb = neighbour_sums(grid, zones, obstacles, metres)
    pooled = (n.sum() + anchor_rate_per_m * anchor_beta_m) / (e.sum() + anchor_beta_m)
    lo = np.array([math.log(pooled) - MU_SPAN, *np.log([BETA_BOUNDS_M[0], TAU_BOUNDS_M[0]])])
    hi = np.array([math.log(pooled) + MU_SPAN, *np.log([BETA_BOUNDS_M[1], TAU_BOUNDS_M[1]])])
    axes = [np.linspace(lo[k], hi[k], count) for k, count in enumerate(COARSE)]
    grid_pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    scores = _objective(grid_pts, n, e, n_nb, e_nb, anchor)
    best = grid_pts[int(np.argmax(scores))]
    best_score = float(scores.max())
    step = (hi - lo) / (np.array(COARSE) - 1)
    stencil = np.stack(np.meshgrid(*[(-1.0, 0.0, 1.0)] * 3, indexing="ij"), axis=-1)
    stencil = stencil.reshape(-1, 3)
    while step.max() > 1e-2:  # the 27 points around the best; halve the step once it holds
        trial = np.clip(best[None, :] + stencil * step[None, :], lo, hi)
        s = _objective(trial, n, e, n_nb, e_nb, anchor)
        k = int(np.argmax(s))
        if s[k] > best_score + 1e-12:
            best, best_score = trial[k], float(s[k])
        else:
            step = step / 2
    mu, beta, tau = (float(v) for v in np.exp(best))
    return RateHyper(mu, beta, tau)


def blocking_k0(levels: Mapping[str, Sequence[float]], default: float) -> float:
    """How many observations of its own a zone's blocking times need to outweigh the
    fab's: within-zone variance of the log times over between-zone variance of their
    levels (one-way random effects, by moments); `default` until `MIN_BLOCKING_ZONES`
    zones have two waits or more."""
    sizes = np.array([len(v) for v in levels.values()], dtype=int)
    if int((sizes >= 2).sum()) < MIN_BLOCKING_ZONES:
        return default
    keep = sizes > 0
    logs = np.log(
        np.maximum(np.concatenate([np.asarray(v, dtype=float) for v in levels.values()]), 1e-3)
    )
    group = np.repeat(np.arange(len(sizes))[keep], sizes[keep])
    k = sizes[keep].astype(float)
    means = np.bincount(group, logs, minlength=len(sizes))[keep] / k
    total = k.sum()
    grand = float((k * means).sum() / total)
    within = float(((logs - np.repeat(means, sizes[keep])) ** 2).sum()) / (total - len(k))
    between_ss = float((k * (means - grand) ** 2).sum())
    n0 = (total - float((k * k).sum()) / total) / (len(k) - 1)
    between = (between_ss / (len(k) - 1) - within) / n0
    if between <= 0:
        return K0_BOUNDS[1]
    return float(min(max(within / between, K0_BOUNDS[0]), K0_BOUNDS[1]))
