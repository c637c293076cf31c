"""The zones of a map: ids, cells and exact metres of a route in each."""

from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.fabmap import load_map
from sim.zones import ZONE_M, ZoneGrid, parse_zone_id

PAPER = ZoneGrid.of_map(load_map("paper"))  # bounds -10, -12, 160, 62


def test_the_paper_map_is_cut_into_ten_metre_squares_from_its_lower_left_corner() -> None:
    assert (PAPER.cols, PAPER.rows, PAPER.size_m) == (17, 8, ZONE_M)
    assert PAPER.zone_at(-10.0, -12.0) == "z0-0"
    assert PAPER.zone_at(0.5, -1.5) == "z1-1"
    z = PAPER.zone("z16-7")  # the top-right cell is cut by the bounds
    assert (z.x0, z.y0, z.x1, z.y1) == (150.0, 58.0, 160.0, 62.0)
    assert PAPER.zone_at(500.0, -500.0) == "z16-0"  # outside: the nearest edge cell
    assert len(list(PAPER.zones())) == 17 * 8


@pytest.mark.parametrize("bad", ["z3", "3-2", "z-1-2", "zone", "z3-x"])
def test_a_malformed_zone_id_says_what_one_looks_like(bad: str) -> None:
    with pytest.raises(ValueError, match="looks like 'z3-2'"):
        parse_zone_id(bad)


def test_a_zone_off_the_map_names_the_columns_and_rows_there_are() -> None:
    with pytest.raises(ValueError, match="columns 0 to 16, rows 0 to 7"):
        PAPER.zone("z17-0")


def test_the_papers_first_leg_crosses_the_diagonal_of_cells() -> None:
    got = PAPER.lengths([(0.0, 0.0), (50.0, 50.0)])
    assert math.isclose(sum(got.values()), math.hypot(50, 50))
    assert got["z1-1"] == pytest.approx(math.hypot(8, 8))  # (0,0) to (8,8): the edge at y=8


xs = st.floats(-10.0, 160.0)
ys = st.floats(-12.0, 62.0)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(xs, ys, xs, ys)
def test_a_segment_cut_at_the_zone_edges_keeps_its_length_and_each_piece_its_zone(
    ax: float, ay: float, bx: float, by: float
) -> None:
    pieces = PAPER.segment_lengths(ax, ay, bx, by)
    assert sum(m for _, m in pieces) == pytest.approx(math.hypot(bx - ax, by - ay), abs=1e-9)
    assert all(m > 0 for _, m in pieces)
    assert all(a != b for (a, _), (b, _) in itertools.pairwise(pieces))
    length = math.hypot(bx - ax, by - ay)
    done = 0.0
    for zone, metres in pieces:  # the middle of each piece lies in its zone
        u = (done + metres / 2) / length
        assert PAPER.zone_at(ax + (bx - ax) * u, ay + (by - ay) * u) == zone
        done += metres
