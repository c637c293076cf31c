"""A robot's schedule: when each of its missions is predicted to start and end, and its margin.

Pure functions of world times [s]. A mission that starts behind its schedule recovers at
the max limits (`sim.planning.on_schedule`), one that is on time follows its planned
legs and ends at their planned end; so a mission is predicted to end at whichever of the
two is later, and its margin is its deadline − (predicted start + its time-optimal
duration at the max limits): the paper's margin, taken before the mission starts.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Queued:
    """What the prediction needs of one mission in a robot's queue."""

    mission_id: str
    deadline_world_s: float  # [s] fixed at submit
    planned_s: float  # [s] its legs' planned durations in all
    min_duration_s: float  # [s] every leg at the max limits, rest to rest
    not_before_world_s: float | None = None  # [s] start_at


@dataclass(frozen=True, slots=True)
class Prediction:
    mission_id: str
    start_world_s: float
    end_world_s: float
    margin_s: float
    ahead_id: str | None  # the mission it starts after; None: the robot is free for it

    @property
    def lateness_s(self) -> float:
        return max(0.0, -self.margin_s)


def running_end_world(
    started_world_s: float, planned_end_s: float, deadline_world_s: float, margin_s: float
) -> float:
    """[s] When a running mission is predicted to end: at its last leg's planned end
    (`planned_end_s` since its start) while it is on time, else as early as its max
    limits allow from where it is (deadline − margin)."""
    return max(started_world_s + planned_end_s, deadline_world_s - margin_s)


def queued_end_world(start_world_s: float, q: Queued) -> float:
    """[s] When a mission that starts at `start_world_s` is predicted to end."""
    on_plan = min(start_world_s + q.planned_s, q.deadline_world_s)
    return max(start_world_s + q.min_duration_s, on_plan)


def predict(free_world_s: float, ahead_id: str | None, queue: Sequence[Queued]) -> list[Prediction]:
    """The queue's predictions, in order, for a robot free from `free_world_s` (when the
    mission `ahead_id` is predicted to end, or now)."""
    out: list[Prediction] = []
    t = free_world_s
    for q in queue:
        start = t if q.not_before_world_s is None else max(t, q.not_before_world_s)
        end = queued_end_world(start, q)
        margin = q.deadline_world_s - (start + q.min_duration_s)
        out.append(Prediction(q.mission_id, start, end, margin, ahead_id))
        t, ahead_id = end, q.mission_id
    return out
