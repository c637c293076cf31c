"""Blocking times as history tells them: some seen whole, some only known to be longer.

A wait sees an obstacle's whole blocking time (from its detection to the way seen clear),
and so does one that left before the robot was at rest. A bypass does not: the obstacle
was still there when the robot, at rest before it, turned aside, so its blocking time is
only known to be longer than that (right-censored). Leaving the bypassed ones out would
keep the short ones of every zone with room to pass and drop the long ones: the times
seen would be far too short. The law of the blocking time is therefore the Kaplan-Meier
estimate over both kinds. The probability it leaves beyond the longest time seen whole
belongs in equal shares to the times only known longer from there on (Efron's
redistribution to the right), each drawn from a fallback law above its own time.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

Sampler = Callable[[np.random.Generator, int], np.ndarray]
"""n draws [s] of a blocking time."""

TAIL_TRIES = 30  # rounds of drawing the fallback above the tail's start before giving up


@dataclass(frozen=True, slots=True)
class BlockingLaw:
    """The Kaplan-Meier law of blocking times: probabilities at the times seen whole, and
    the rest above the times only known longer past the last of them."""

    times_s: np.ndarray  # (K,) [s] the distinct times seen whole, ascending
    probs: np.ndarray  # (K,) their probabilities
    tail_from_s: np.ndarray
    """(M,) [s] the times only known longer, from the last time seen whole on (or that time
    alone when there is none): each starts an equal share of the tail."""
    tail_mass: float  # the probability beyond the last time seen whole

    @classmethod
    def of(cls, exact_s: Sequence[float], longer_s: Sequence[float] = ()) -> BlockingLaw:
        """The law of blocking times `exact_s` seen whole and `longer_s` only known to be
        longer [s] (a time seen whole equal to one known longer counts first)."""
        exact = np.asarray(exact_s, dtype=float)
        longer = np.asarray(longer_s, dtype=float)
        every = np.concatenate([exact, longer])
        if not len(every):
            return cls(np.empty(0), np.empty(0), np.zeros(1), 1.0)
        times, ends = np.unique(exact, return_counts=True)
        at_risk = (len(every) - np.searchsorted(np.sort(every), times, "left")).astype(float)
        survive = np.cumprod(1.0 - ends / at_risk) if len(times) else np.empty(0)
        before = np.concatenate([[1.0], survive[:-1]]) if len(times) else np.empty(0)
        probs = before - survive
        tail = float(survive[-1]) if len(times) else 1.0
        last = float(times[-1]) if len(times) else 0.0
        beyond = np.sort(longer[longer >= last])
        return cls(times, probs, beyond if len(beyond) else np.array([last]), max(tail, 0.0))

    def draw(self, rng: np.random.Generator, n: int, fallback: Sampler) -> np.ndarray:
        """n draws [s]: a time seen whole with its probability, else `fallback` above one of
        `tail_from_s` (or that time itself when the fallback has no room left there)."""
        out = np.empty(n)
        in_tail = rng.random(n) < self.tail_mass
        k = int((~in_tail).sum())
        if k:
            p = self.probs / self.probs.sum()
            out[~in_tail] = self.times_s[rng.choice(len(self.times_s), k, p=p)]
        todo = np.flatnonzero(in_tail)
        above = self.tail_from_s[rng.integers(0, len(self.tail_from_s), len(todo))]
        for _ in range(TAIL_TRIES):
            if not len(todo):
                break
            got = fallback(rng, len(todo))
            ok = got > above
            out[todo[ok]] = got[ok]
            todo, above = todo[~ok], above[~ok]
        out[todo] = above
        return out

    def survival(self, t_s: float, fallback: Survival) -> float:
        """P(blocking time > `t_s`) under this law, `fallback`'s survival above each of
        `tail_from_s` in the tail (as `draw` draws it)."""
        above = float(self.probs[self.times_s > t_s].sum())
        return above + self.tail_mass * float(np.mean(self._tail_survival(t_s, fallback)))

    def _tail_survival(self, t_s: float, fallback: Survival) -> np.ndarray:
        """(M,) P(a draw of each tail share > `t_s`): 1 from its own start on, else the
        fallback's survival at `t_s` over its survival at that start."""
        starts = self.tail_from_s
        out = np.ones(len(starts))
        below = starts < t_s
        if below.any():
            at = fallback(np.array([t_s]))[0]
            out[below] = at / np.maximum(fallback(starts[below]), 1e-300)
        return np.minimum(out, 1.0)

    def draw_above(
        self,
        rng: np.random.Generator,
        n: int,
        t_s: float,
        fallback: Survival,
        fallback_above: AboveSampler,
    ) -> np.ndarray:
        """n draws [s] of a blocking time known to be longer than `t_s`: a time seen whole
        beyond it, or a tail share (`fallback_above` past both its start and `t_s`), each
        in proportion to its probability of being longer than `t_s`."""
        later = self.times_s > t_s
        weights = np.concatenate(
            [
                self.probs[later],
                self.tail_mass / len(self.tail_from_s) * self._tail_survival(t_s, fallback),
            ]
        )
        if weights.sum() <= 0:
            return fallback_above(rng, np.full(n, t_s))
        pick = rng.choice(len(weights), n, p=weights / weights.sum())
        k = int(later.sum())
        out = np.empty(n)
        seen = pick < k
        out[seen] = self.times_s[later][pick[seen]]
        starts = np.maximum(self.tail_from_s[pick[~seen] - k], t_s)
        out[~seen] = fallback_above(rng, starts)
        return out


Survival = Callable[[np.ndarray], np.ndarray]
"""P(blocking time > t) at each of the times t [s] given."""
AboveSampler = Callable[[np.random.Generator, np.ndarray], np.ndarray]
"""One draw [s] of a blocking time longer than each of the bounds [s] given."""

_ERFC = np.frompyfunc(math.erfc, 1, 1)


def lognormal_survival(t_s: np.ndarray, median_s: float, sigma: float) -> np.ndarray:
    """P(T > t) at each of `t_s` [s] for T log-normal of median `median_s` [s] and log
    standard deviation `sigma`."""
    t = np.asarray(t_s, dtype=float)
    z = (np.log(np.maximum(t, 1e-300)) - math.log(median_s)) / max(sigma, 1e-12)
    out = 0.5 * _ERFC(z / math.sqrt(2)).astype(float)
    return np.where(t > 0, out, 1.0)


def lognormal_above(
    rng: np.random.Generator, bounds_s: np.ndarray, median_s: float, sigma: float
) -> np.ndarray:
    """One draw [s] of that log-normal beyond each of `bounds_s` [s]: a standard normal
    beyond each bound's z, by rejection (Robert's exponential proposal past z = 0.5, so
    that a bound deep in the tail costs a few rounds, not millions)."""
    b = np.asarray(bounds_s, dtype=float)
    a = np.where(
        b > 0, (np.log(np.maximum(b, 1e-300)) - math.log(median_s)) / max(sigma, 1e-12), -np.inf
    )
    z = np.empty(len(a))
    todo = np.arange(len(a))
    for _ in range(TAIL_TRIES * 10):
        if not len(todo):
            break
        at = a[todo]
        near = at <= 0.5
        alpha = (np.maximum(at, 0.5) + np.sqrt(np.maximum(at, 0.5) ** 2 + 4)) / 2
        tail = at + rng.exponential(1.0, len(todo)) / alpha
        got = np.where(near, rng.standard_normal(len(todo)), tail)
        u = rng.random(len(todo))
        ok = np.where(near, got > at, u <= np.exp(-((got - alpha) ** 2) / 2))
        z[todo[ok]] = got[ok]
        todo = todo[~ok]
    z[todo] = a[todo]  # not reached in practice: each round keeps at least a third
    return np.asarray(np.maximum(median_s * np.exp(sigma * z), b), dtype=float)
