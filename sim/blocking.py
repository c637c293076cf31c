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
