"""The floor as square cells, the unit of traffic reservations (`sim.traffic`).

A robot's *disc* is the circle round its footprint widened by half the protective field:
two robots whose discs lie in disjoint sets of cells keep at least the protective field
between their chassis. A cell is a 64-bit key (its column and row packed), so that sets
of cells are sorted integer arrays and every set operation is numpy's.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

Keys = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]

_OFFSET = 1 << 30  # columns and rows are shifted to be positive before packing
_STRIDE = 1 << 31


def key_of(col: npt.NDArray[np.int64], row: npt.NDArray[np.int64]) -> Keys:
    """(n,) the keys of cells (col, row)."""
    out: Keys = (col + _OFFSET) * _STRIDE + (row + _OFFSET)
    return out


def centres(keys: Keys, cell_m: float) -> FloatArray:
    """(n, 2) [m] the centres of the cells `keys`."""
    col = keys // _STRIDE - _OFFSET
    row = keys % _STRIDE - _OFFSET
    return np.column_stack(((col + 0.5) * cell_m, (row + 0.5) * cell_m))


def disc_cells(
    xy: FloatArray, radius_m: float, cell_m: float
) -> tuple[Keys, npt.NDArray[np.int64]]:
    """The cells each disc of radius `radius_m` round the points `xy` (n, 2) touches:
    (keys (m,), index of the point (m,)), point by point in order. Exact: a cell counts
    when the disc reaches into its square."""
    n = len(xy)
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    k = math.ceil(radius_m / cell_m) + 1
    off = np.arange(-k, k + 1, dtype=np.int64)
    dc, dr = (a.ravel() for a in np.meshgrid(off, off, indexing="ij"))
    col0 = np.floor(xy[:, 0] / cell_m).astype(np.int64)
    row0 = np.floor(xy[:, 1] / cell_m).astype(np.int64)
    col = col0[:, None] + dc[None, :]
    row = row0[:, None] + dr[None, :]
    half = cell_m / 2
    gx = np.maximum(np.abs(xy[:, 0, None] - (col + 0.5) * cell_m) - half, 0.0)
    gy = np.maximum(np.abs(xy[:, 1, None] - (row + 0.5) * cell_m) - half, 0.0)
    inside = gx * gx + gy * gy <= radius_m * radius_m
    point = np.broadcast_to(np.arange(n, dtype=np.int64)[:, None], col.shape)[inside]
    return key_of(col[inside], row[inside]), point


def first_touch(keys: Keys, point: npt.NDArray[np.int64]) -> tuple[Keys, npt.NDArray[np.int64]]:
    """Each distinct cell of `keys` once, sorted, with the first point that touches it
    (`keys` and `point` as `disc_cells` gives them: in the order of the points)."""
    uniq, first = np.unique(keys, return_index=True)
    return uniq, point[first]


def shared(keys: Keys) -> tuple[npt.NDArray[np.int64], list[npt.NDArray[np.int64]]]:
    """The cells that several entries of `keys` name: the order that sorts `keys` (stable),
    and for each count c >= 2, a (g, c) array of the positions, in that sorted order, of
    the entries of the g cells named c times each."""
    order = np.argsort(keys, kind="stable")
    k = keys[order]
    starts = np.flatnonzero(np.concatenate(([True], k[1:] != k[:-1]))) if len(k) else order
    counts = np.diff(np.append(starts, len(k)))
    groups = [starts[counts == c][:, None] + np.arange(c) for c in np.unique(counts[counts >= 2])]
    return order, groups


def angle_gap(a: FloatArray | float, b: FloatArray | float) -> FloatArray:
    """|a - b| wrapped to [0, π] [rad]."""
    d = np.abs((np.asarray(a) - np.asarray(b) + math.pi) % (2 * math.pi) - math.pi)
    out: FloatArray = d
    return out
