"""A mission's lifecycle: its statuses and the transitions between them, written down once."""

from __future__ import annotations

import enum


class MissionStatus(enum.StrEnum):
    QUEUED = "queued"
    RUNNING = "running"
    COMPLETED = "completed"
    CANCELLED = "cancelled"
    FAILED = "failed"
    INTERRUPTED = "interrupted"

    @property
    def ended(self) -> bool:
        return self in ENDED


ENDED: frozenset[MissionStatus] = frozenset(
    {
        MissionStatus.COMPLETED,
        MissionStatus.CANCELLED,
        MissionStatus.FAILED,
        MissionStatus.INTERRUPTED,
    }
)

# queued -> running when its robot starts it; any live status -> an end. Nothing leaves an
# end: a late record about an ended mission changes nothing.
ALLOWED: dict[MissionStatus, frozenset[MissionStatus]] = {
    MissionStatus.QUEUED: frozenset(
        {
            MissionStatus.RUNNING,
            MissionStatus.CANCELLED,
            MissionStatus.FAILED,
            MissionStatus.INTERRUPTED,
        }
    ),
    MissionStatus.RUNNING: ENDED,
    **{s: frozenset() for s in ENDED},
}


class TransitionError(RuntimeError):
    """A status change the lifecycle does not allow: a bug in the caller, never bad input."""


def check_transition(old: MissionStatus, new: MissionStatus) -> None:
    if new not in ALLOWED[old]:
        raise TransitionError(f"A mission cannot go from {old} to {new}.")
