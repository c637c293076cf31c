"""The world clock: one per service, sim seconds advancing at `speed` times the wall clock."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Protocol


class Clock(Protocol):
    """World sim time and its wall time: the one clock of a service and its workers."""

    @property
    def speed(self) -> float:
        """sim seconds per wall second"""
        ...

    def now(self) -> float: ...
    def unix_now(self) -> float: ...
    def wall_of(self, world_s: float) -> float: ...
    def iso(self, world_s: float) -> str: ...
    def world_of_unix(self, unix_s: float) -> float: ...


class _WallTime:
    """World time <-> wall time, from `speed` and `epoch_wall` (the Unix time at world 0)."""

    __slots__ = ()
    speed: float
    epoch_wall: float

    def wall_of(self, world_s: float) -> float:
        """[s] Unix wall time at which the world clock reads `world_s`."""
        return self.epoch_wall + world_s / self.speed

    def iso(self, world_s: float) -> str:
        """ISO 8601 UTC wall time at which the world clock reads `world_s`."""
        return iso_from_unix(self.wall_of(world_s))

    def world_of_unix(self, unix_s: float) -> float:
        """[s] world sim time at Unix wall time `unix_s`."""
        return (unix_s - self.epoch_wall) * self.speed


@dataclass(frozen=True, slots=True)
class WorldClock(_WallTime):
    """Maps wall time to world sim time and back, on a time base that every process of
    the service reads alike.

    Every process computes `now()` from the same epoch on the same base. The default base,
    `time.monotonic`, is system-wide on Linux, so workers and the API agree on the world
    time without messages; workers on other machines need a base that is shared across
    them, `time.time` (kept in step by NTP, `--workers-on ray`), and then the world moves
    with the wall clock's corrections. A base is a module-level function: the clock is
    pickled to every worker, and the base goes by name.
    """

    speed: float  # sim seconds per wall second
    epoch_base: float  # [s] time_base() at world time 0
    epoch_wall: float  # [s] time.time() at world time 0 (Unix)
    time_base: Callable[[], float] = time.monotonic  # [s] a clock every worker reads alike

    @classmethod
    def start(cls, speed: float, time_base: Callable[[], float] = time.monotonic) -> WorldClock:
        return cls(speed=speed, epoch_base=time_base(), epoch_wall=time.time(), time_base=time_base)

    def now(self) -> float:
        """[s] world sim time now."""
        return (self.time_base() - self.epoch_base) * self.speed

    def unix_now(self) -> float:
        """[s] Unix wall time now."""
        return time.time()


def iso_from_unix(unix_s: float) -> str:
    """ISO 8601 UTC with milliseconds and a `Z`, e.g. 2025-01-02T03:04:05.678Z.

    Rounded to the millisecond (isoformat alone truncates), so that two sums that differ
    by a float's last bits name the same instant."""
    return (
        datetime.fromtimestamp(round(unix_s, 3), UTC)
        .isoformat(timespec="milliseconds")
        .replace("+00:00", "Z")
    )


def iso_now() -> str:
    return iso_from_unix(time.time())


@dataclass(slots=True)
class ManualClock(_WallTime):
    """A world clock that moves only when told to: the in-process backend's, for tests."""

    speed: float = 1.0
    epoch_wall: float = 1_700_000_000.0  # [s] Unix time at world time 0
    t_s: float = 0.0  # [s] world sim time now

    def advance(self, dt_s: float) -> None:
        self.t_s += dt_s

    def now(self) -> float:
        return self.t_s

    def unix_now(self) -> float:
        return self.wall_of(self.t_s)
