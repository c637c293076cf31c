"""The obstacles a worker knows (the API's, and those its robots spawned) and what each
mission's robot sees of them."""

from __future__ import annotations

from collections import OrderedDict
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from sim.types import Obstacle

MAX_REMOVED_IDS = 10_000  # operator-removed obstacle ids remembered, never to resurrect


class KnownObstacles:
    """Every obstacle a worker knows. One leaves only when an operator removes it, or when
    its lifetime has passed for every robot of the worker: a robot's clock may lag the
    world's, and it must see the obstacle for as long as it would have offline."""

    def __init__(self) -> None:
        self._known: dict[str, Obstacle] = {}
        self._removed: OrderedDict[str, None] = OrderedDict()
        self.shared: list[Obstacle] = []  # those every robot sees (no owner)
        # per mission with scripted obstacles of its own: the shared ones and its own
        self._views: dict[str, list[Obstacle]] = {}

    def change(self, added: tuple[Obstacle, ...], removed: tuple[str, ...]) -> None:
        """The API's change: `removed` never come back, `added` are known from now on."""
        for oid in removed:
            self._removed[oid] = None
            self._known.pop(oid, None)
        while len(self._removed) > MAX_REMOVED_IDS:
            self._removed.popitem(last=False)
        for o in added:
            if o.id not in self._removed:
                self._known[o.id] = o
        self._rebuild()

    def spawned(self, obstacle: Obstacle) -> bool:
        """Keep an obstacle a robot spawned; False when it is known already (a repeat of a
        step past a checkpoint) or was removed meanwhile."""
        if obstacle.id in self._removed or obstacle.id in self._known:
            return False
        self._known[obstacle.id] = obstacle
        self._rebuild()
        return True

    def prune(self, t_min: float) -> bool:
        """Forget the obstacles whose lifetime has passed by world time `t_min` [s] (the
        worker's robot furthest behind); whether any was."""
        dead = [
            oid
            for oid, o in self._known.items()
            if o.lifetime_s is not None and t_min >= o.appeared_s + o.lifetime_s
        ]
        for oid in dead:
            del self._known[oid]
        if dead:
            self._rebuild()
        return bool(dead)

    def seen_in(self, mission_id: str | None) -> list[Obstacle]:
        """The obstacles the robot running `mission_id` sees (None: no mission)."""
        if not self._views or mission_id is None:
            return self.shared
        return self._views.get(mission_id, self.shared)

    def _rebuild(self) -> None:
        known = list(self._known.values())
        self.shared = [o for o in known if o.owner is None]
        owners = {o.owner for o in known if o.owner is not None}
        self._views = {m: [o for o in known if o.seen_by(m)] for m in owners}
