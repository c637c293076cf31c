"""What delays a robot, by id: another robot or an obstacle, and its wire form `robot:<id>`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from sim.pickling import fast_state

CauseKind = Literal["robot", "obstacle"]
_KINDS: tuple[CauseKind, ...] = ("robot", "obstacle")
UNKNOWN = "unknown"  # the wire form of a delay whose cause is not known


@fast_state
@dataclass(frozen=True, slots=True)
class Cause:
    """A robot or an obstacle, by id; `str` gives the form the events, the API and the
    history carry: `robot:<id>` or `obstacle:<id>`. A robot's footprint in the others'
    laser scenes has its cause's form as its obstacle id, so what the lasers met names its
    cause."""

    kind: CauseKind
    id: str

    @classmethod
    def of_robot(cls, robot_id: str) -> Cause:
        return cls("robot", robot_id)

    @classmethod
    def of_obstacle(cls, obstacle_id: str) -> Cause:
        return cls("obstacle", obstacle_id)

    @classmethod
    def parse(cls, text: str) -> Cause | None:
        """The cause `text` spells (`robot:<id>`, `obstacle:<id>`; the id is everything
        after the first colon), or None for anything else (`unknown`, `start`, ...)."""
        kind, sep, what = text.partition(":")
        for k in _KINDS:
            if sep and kind == k:
                return cls(k, what)
        return None

    @property
    def robot_id(self) -> str | None:
        """The robot it is, when it is one."""
        return self.id if self.kind == "robot" else None

    def __str__(self) -> str:
        return f"{self.kind}:{self.id}"


def text_of(cause: Cause | None) -> str:
    """The wire form of `cause`: `robot:<id>`, `obstacle:<id>`, or `unknown` for None."""
    return UNKNOWN if cause is None else str(cause)
