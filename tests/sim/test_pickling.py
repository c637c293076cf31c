"""`sim.pickling.fast_state`: a checkpoint's bytes are those `dataclasses`' own state
gives, and a restore gives the same objects."""

from __future__ import annotations

import copy
import copyreg
import dataclasses
import io
import pickle
from dataclasses import dataclass
from typing import Any

import pytest

from sim.fabmap import load_map
from sim.pickling import fast_state
from sim.robot import RobotSim
from sim.scenarios import paper_mission
from sim.types import Obstacle, Rect


class _DataclassesOwnState(pickle.Pickler):
    """Pickles every frozen slotted dataclass as `dataclasses` does: the list of its
    fields' values, looked up by `dataclasses.fields`."""

    def reducer_override(self, obj: Any) -> Any:
        cls = type(obj)
        params = getattr(cls, "__dataclass_params__", None)
        if params is not None and params.frozen and "__slots__" in cls.__dict__:
            state = [getattr(obj, f.name) for f in dataclasses.fields(obj)]
            return copyreg.__newobj__, (cls,), state  # type: ignore[attr-defined]
        return NotImplemented


def _own_bytes(obj: object) -> bytes:
    buf = io.BytesIO()
    _DataclassesOwnState(buf, protocol=pickle.HIGHEST_PROTOCOL).dump(obj)
    return buf.getvalue()


def _robot_mid_scenario(n: int, steps: int) -> RobotSim:
    fab = load_map("paper")
    robot = RobotSim(paper_mission(n).start, fab, seed=3)
    robot.start_mission(paper_mission(n), f"m{n}")
    world: list[Obstacle] = []
    for k in range(steps):
        world.extend(robot.step(world, k * robot.config.dt_s).spawned)
    return robot


@pytest.mark.parametrize(("n", "steps"), [(1, 1), (3, 2500), (4, 4000)])
def test_a_checkpoint_has_the_bytes_of_dataclasses_own_state(n: int, steps: int) -> None:
    robot = _robot_mid_scenario(n, steps)
    state = {k: v for k, v in robot.__dict__.items() if k != "fab_map"}
    blob = robot.checkpoint()
    assert blob == _own_bytes(state)
    again = RobotSim.restore(blob, robot.fab_map)
    assert again.plan == robot.plan
    for k in range(steps, steps + 300):  # both go on alike, disturbances and all
        t = k * robot.config.dt_s
        assert again.step([], t) == robot.step([], t)
        assert again.true_state() == robot.true_state()
        assert again.telemetry() == robot.telemetry()


def test_a_restored_object_equals_the_original_and_stays_frozen() -> None:
    obstacle = Obstacle("o1", Rect(1.0, 2.0, 0.5, 0.4, 0.3, "obstacle", "box"), 4.0, None)
    blob = pickle.dumps(obstacle, protocol=pickle.HIGHEST_PROTOCOL)
    assert blob == _own_bytes(obstacle)
    back = pickle.loads(blob)
    assert back == obstacle and back is not obstacle
    with pytest.raises(dataclasses.FrozenInstanceError):
        back.id = "o2"


def test_only_frozen_slotted_dataclasses_are_taken() -> None:
    @dataclass(slots=True)
    class Mutable:
        a: int

    @dataclass(frozen=True)
    class NoSlots:
        a: int

    class Plain:
        pass

    for cls in (Mutable, NoSlots, Plain):
        with pytest.raises(TypeError, match="frozen dataclass with slots=True"):
            fast_state(cls)


def test_a_single_field_class_round_trips() -> None:
    @fast_state
    @dataclass(frozen=True, slots=True)
    class One:
        a: float

    assert One.__getstate__(One(2.5)) == [2.5]
    assert copy.deepcopy(One(2.5)) == One(2.5)  # through the same two methods
