"""A uniform grid over the robots' centres: who stands within a radius of a point, without
a scan of every robot. The shared world keeps one, moved in place as each state arrives."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np

from sim.geometry import FloatArray

_GROW = 64  # slots added to the packed array when it is full
_FEW = 24  # candidates up to this many are decided in Python, more in arrays
# The grid decides in float64 arrays, where a square is x * x; the all-robots scan it
# replaces wrote `dx ** 2` (libm's pow, which differs from x * x in the last bit for about
# 1 in 1,000 numbers). A centre this close (relatively) to the radius is decided again as
# the scan decided it, so that both answer the same robots at the boundary.
_BORDER_REL = 1e-12


class FootprintGrid:
    """Keys (robot ids) at points (x, y) [m] in square cells of `cell_m` [m].

    The points live in one packed (capacity, 2) array, a row per key, written in place by
    `put`; a cell holds the rows whose point lies in it. `within` answers the keys whose
    point lies within a radius of a point, in the order the keys were first put (since
    they were last removed): the order of a dict of the same puts and removes.
    A point that is not finite lies in no cell and is within no radius.
    """

    def __init__(self, cell_m: float) -> None:
        if not (math.isfinite(cell_m) and cell_m > 0.0):
            raise ValueError(f"cell_m must be a positive number of metres; got {cell_m!r}")
        self.cell_m = cell_m
        self._xy: FloatArray = np.zeros((_GROW, 2))
        """(capacity, 2) each row's point [m]."""
        self._seq: list[int] = [0] * _GROW  # when each row's key was first put
        self._row: dict[str, int] = {}
        self._keys: list[str | None] = [None] * _GROW
        self._cell_of: list[tuple[int, int] | None] = [None] * _GROW
        self._cells: dict[tuple[int, int], set[int]] = {}
        self._free: list[int] = list(range(_GROW - 1, -1, -1))
        self._next_seq = 0

    def __len__(self) -> int:
        return len(self._row)

    def __contains__(self, key: object) -> bool:
        return key in self._row

    def __iter__(self) -> Iterator[str]:
        """The keys, in the order of `within`."""
        return iter(sorted(self._row, key=lambda k: self._seq[self._row[k]]))

    def _cell(self, x: float, y: float) -> tuple[int, int] | None:
        if not (math.isfinite(x) and math.isfinite(y)):
            return None
        c = self.cell_m
        return math.floor(x / c), math.floor(y / c)

    def put(self, key: str, x: float, y: float) -> None:
        """Place `key` at (x, y) [m]: its row is moved in place, or a row is taken for it."""
        row = self._row.get(key)
        if row is None:
            if not self._free:
                self._grow()
            row = self._free.pop()
            self._row[key] = row
            self._keys[row] = key
            self._seq[row] = self._next_seq
            self._next_seq += 1
        self._xy[row, 0] = x
        self._xy[row, 1] = y
        cell = self._cell(x, y)
        old = self._cell_of[row]
        if cell != old:
            if old is not None:
                members = self._cells[old]
                members.discard(row)
                if not members:
                    del self._cells[old]
            if cell is not None:
                self._cells.setdefault(cell, set()).add(row)
            self._cell_of[row] = cell

    def remove(self, key: str) -> None:
        """Forget `key` (nothing happens if it is not there)."""
        row = self._row.pop(key, None)
        if row is None:
            return
        old = self._cell_of[row]
        if old is not None:
            members = self._cells[old]
            members.discard(row)
            if not members:
                del self._cells[old]
        self._cell_of[row] = None
        self._keys[row] = None
        self._free.append(row)

    def _grow(self) -> None:
        cap = len(self._keys)
        self._xy = np.concatenate((self._xy, np.zeros((_GROW, 2))))
        self._seq.extend([0] * _GROW)
        self._keys.extend([None] * _GROW)
        self._cell_of.extend([None] * _GROW)
        self._free.extend(range(cap + _GROW - 1, cap - 1, -1))

    def within(self, x: float, y: float, radius_m: float, skip: str | None = None) -> list[str]:
        """The keys (but `skip`) whose point lies within `radius_m` [m] of (x, y), the
        boundary included, as `(px - x) ** 2 + (py - y) ** 2 <= radius_m ** 2` decides it;
        in the order they were first put."""
        if not (math.isfinite(x) and math.isfinite(y)):
            return []
        c = self.cell_m
        reach = radius_m * (1.0 + 1e-9) + 1e-9  # a point at the radius may round outward
        i0, i1 = math.floor((x - reach) / c), math.floor((x + reach) / c)
        j0, j1 = math.floor((y - reach) / c), math.floor((y + reach) / c)
        cells = self._cells
        rows: list[int] = []
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                members = cells.get((i, j))
                if members:
                    rows.extend(members)
        mine = self._row.get(skip) if skip is not None else None
        if mine is not None and mine in rows:
            rows.remove(mine)
        if not rows:
            return []
        r2 = radius_m**2
        picked: list[int]
        if len(rows) <= _FEW:
            pts = self._xy[rows].tolist()
            picked = [
                row
                for row, (px, py) in zip(rows, pts, strict=True)
                if (px - x) ** 2 + (py - y) ** 2 <= r2
            ]
        else:
            idx = np.array(rows, dtype=np.intp)
            d = self._xy[idx]
            d -= (x, y)
            d2 = np.einsum("nk,nk->n", d, d)
            inside = d2 <= r2
            border = np.abs(d2 - r2) <= _BORDER_REL * r2
            if border.any():
                for n in np.flatnonzero(border).tolist():
                    dx, dy = float(d[n, 0]), float(d[n, 1])
                    inside[n] = dx**2 + dy**2 <= r2
            picked = idx[inside].tolist()
        picked.sort(key=self._seq.__getitem__)
        keys = self._keys
        return [k for k in (keys[r] for r in picked) if k is not None]
