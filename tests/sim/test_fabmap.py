"""The fab map: validation, loading, free points and segments."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sim.fabmap import FabMap, builtin_map_names, load_map, map_from_dict
from sim.types import Rect


def small_map(**overrides: object) -> dict[str, object]:
    data: dict[str, object] = {
        "name": "bay",
        "bounds": [0.0, 0.0, 20.0, 10.0],
        "fixtures": [
            {
                "name": "etch 1",
                "kind": "equipment",
                "cx": 5.0,
                "cy": 5.0,
                "length_m": 2.0,
                "width_m": 1.0,
                "yaw": 0.0,
            },
            {
                "name": "wall",
                "kind": "wall",
                "cx": 15.0,
                "cy": 5.0,
                "length_m": 0.2,
                "width_m": 6.0,
                "yaw": 0.3,
            },
        ],
    }
    data.update(overrides)
    return data


def with_fixture(index: int, **changes: object) -> dict[str, object]:
    data = small_map()
    fixtures = [dict(f) for f in data["fixtures"]]  # type: ignore[union-attr]
    fixtures[index].update(changes)
    data["fixtures"] = fixtures
    return data


@pytest.mark.parametrize(
    ("data", "words"),
    [
        (small_map(colour="blue"), ["unknown key", "'colour'"]),
        ({"name": "bay", "fixtures": []}, ["missing", "'bounds'"]),
        (small_map(name=""), ["name"]),
        (small_map(bounds=[0.0, 0.0, 20.0]), ["bounds"]),
        (small_map(bounds=[20.0, 0.0, 0.0, 10.0]), ["bounds", "xmin < xmax"]),
        (small_map(bounds=[0.0, 0.0, float("inf"), 10.0]), ["bounds[2]", "finite"]),
        (small_map(bounds=[0.0, "0", 20.0, 10.0]), ["bounds[1]", "number"]),
        (small_map(fixtures={"a": 1}), ["fixtures", "list"]),
        (with_fixture(1, width_m=-1.0), ["fixtures[1]", "width_m", "positive"]),
        (with_fixture(0, length_m=0.0), ["fixtures[0]", "length_m", "positive"]),
        (with_fixture(0, cx="5"), ["fixtures[0].cx", "number"]),
        (with_fixture(0, cy=float("nan")), ["fixtures[0].cy", "finite"]),
        (with_fixture(0, yaw=True), ["fixtures[0].yaw", "number"]),
        (with_fixture(0, kind="robot"), ["fixtures[0].kind", "equipment", "'robot'"]),
        (with_fixture(1, height_m=3.0), ["fixtures[1]", "unknown key", "'height_m'"]),
        (with_fixture(0, cx=19.5), ["fixtures[0]", "'etch 1'", "outside", "bounds"]),
        (with_fixture(0, name=3), ["fixtures[0].name", "string"]),
    ],
)
def test_map_validation_names_the_bad_field(data: object, words: list[str]) -> None:
    with pytest.raises(ValueError) as exc:
        map_from_dict(data, "test map")
    message = str(exc.value)
    assert message.startswith("test map: ")
    for word in words:
        assert word in message


def test_missing_fixture_key_is_named() -> None:
    data = small_map()
    del data["fixtures"][0]["width_m"]  # type: ignore[index]
    with pytest.raises(ValueError, match=r"fixtures\[0\]: missing key\(s\) 'width_m'"):
        map_from_dict(data)


def test_yaw_defaults_to_zero() -> None:
    data = small_map()
    del data["fixtures"][0]["yaw"]  # type: ignore[index]
    assert map_from_dict(data).fixtures[0].yaw == 0.0


def test_fab_map_constructed_in_code_is_validated() -> None:
    with pytest.raises(ValueError, match=r"fixtures\[0\] \('x'\)\.width_m"):
        FabMap("m", (0.0, 0.0, 10.0, 10.0), (Rect(5.0, 5.0, 1.0, -1.0, name="x"),))


def test_to_dict_round_trips() -> None:
    for m in (map_from_dict(small_map()), load_map("paper"), load_map("open")):
        again = map_from_dict(json.loads(json.dumps(m.to_dict())))
        assert again == m
        assert again.to_dict() == m.to_dict()
    assert map_from_dict(small_map()).to_dict() == small_map()


def test_builtin_maps_load() -> None:
    assert set(builtin_map_names()) >= {"open", "paper"}
    open_map = load_map("open")
    assert open_map.name == "open"
    assert open_map.bounds == (-150.0, -150.0, 150.0, 150.0)
    assert open_map.fixtures == ()
    paper = load_map("paper")
    assert paper.name == "paper"
    assert paper.bounds == (-10.0, -12.0, 160.0, 62.0)
    assert {f.kind for f in paper.fixtures} == {"equipment", "wall"}
    assert len(paper.rects) == len(paper.fixtures) + 4  # and the boundary walls


def test_unknown_builtin_name_lists_the_known_ones() -> None:
    with pytest.raises(ValueError, match="unknown map 'fab9'") as exc:
        load_map("fab9")
    assert "open" in str(exc.value) and "paper" in str(exc.value)


def test_load_map_from_a_file(tmp_path: Path) -> None:
    path = tmp_path / "bay.json"
    path.write_text(json.dumps(small_map()))
    assert load_map(str(path)) == map_from_dict(small_map())
    bad = tmp_path / "bad.json"
    bad.write_text('{"name": "bay",\n "bounds": [0, 0, 1, 1],\n "fixtures": [}')
    with pytest.raises(ValueError, match=r"bad\.json.*not valid JSON.*line 3"):
        load_map(str(bad))
    wrong = tmp_path / "wrong.json"
    wrong.write_text(json.dumps(with_fixture(0, width_m=0)))
    with pytest.raises(ValueError, match=r"wrong\.json.*fixtures\[0\].*width_m"):
        load_map(str(wrong))


def test_is_free() -> None:
    m = map_from_dict(small_map())  # etch 1: x in [4, 6], y in [4.5, 5.5]
    assert m.is_free(2.0, 2.0)
    assert not m.is_free(5.0, 5.0)
    assert not m.is_free(6.0, 5.0)  # on the edge
    assert m.is_free(6.4, 5.0, margin=0.3)
    assert not m.is_free(6.2, 5.0, margin=0.3)
    assert not m.is_free(-1.0, 5.0)  # off the floor
    assert not m.is_free(0.2, 5.0, margin=0.3)  # too near its edge
    assert not m.is_free(15.0, 5.0)  # inside the rotated wall


def test_segment_is_free() -> None:
    m = map_from_dict(small_map())
    assert m.segment_is_free((1.0, 2.0), (10.0, 2.0), 0.5)
    assert not m.segment_is_free((1.0, 5.0), (10.0, 5.0), 0.1)  # through etch 1
    assert m.segment_is_free((1.0, 6.1), (10.0, 6.1), 0.5)  # 0.6 m above it
    assert not m.segment_is_free((1.0, 6.1), (10.0, 6.1), 0.7)
    # Rounded ends: passing a corner diagonally is judged by the true distance.
    assert m.segment_is_free((6.5, 6.5), (8.0, 8.0), 0.7)  # 0.707 m from corner (6, 5.5)
    assert not m.segment_is_free((1.0, 2.0), (25.0, 2.0), 0.5)  # leaves the floor
    assert not m.segment_is_free((1.0, 0.3), (10.0, 0.3), 0.5)  # too near its edge
    assert not m.segment_is_free((12.0, 5.0), (18.0, 5.0), 0.2)  # through the wall
    with pytest.raises(ValueError, match="half_width_m"):
        m.segment_is_free((1.0, 2.0), (2.0, 2.0), -1.0)
