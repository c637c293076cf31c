"""`service.workers.loop.HeapFreeze`: a worker's heap frozen when its robots first come
and each time they grew by a quarter, and nothing it froze kept alive once dropped."""

from __future__ import annotations

import gc
import weakref
from collections.abc import Iterator

import pytest

from service.workers.loop import HeapFreeze
from sim.fabmap import load_map
from sim.robot import RobotSim
from sim.types import Pose


@pytest.fixture
def clean_heap() -> Iterator[None]:
    gc.unfreeze()
    yield
    gc.unfreeze()  # the test process's heap as it was


@pytest.mark.usefixtures("clean_heap")
def test_the_heap_is_frozen_when_the_robots_come_and_grow_by_a_quarter() -> None:
    heap = HeapFreeze()
    assert not heap.update(0)  # no robot yet: nothing long-lived to keep out
    assert gc.get_freeze_count() == 0
    froze = [n for n in (1, 1, 2, 3, 4, 5, 6, 7, 7, 8, 9, 10, 40, 45, 50, 51) if heap.update(n)]
    assert froze == [1, 2, 3, 4, 6, 8, 40, 51]  # each above 1.25 times the last
    assert gc.get_freeze_count() > 0
    assert not heap.update(20)  # fewer robots than at the last freeze: nothing to do
    heap.thaw()
    assert gc.get_freeze_count() == 0
    assert heap.update(1)  # frozen again from the start


@pytest.mark.usefixtures("clean_heap")
def test_a_frozen_robot_is_freed_once_dropped() -> None:
    robot = RobotSim(Pose(0.0, 0.0, 0.0), load_map("open"))
    for k in range(50):
        robot.step([], k * robot.config.dt_s)
    gone = weakref.ref(robot)
    assert HeapFreeze().update(1)
    del robot
    assert gone() is None  # freed by its reference count, frozen or not
