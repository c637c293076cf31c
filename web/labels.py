"""Labels that never overlap: each placed where it meets no other, at the overview camera.

viser draws a label at a constant size on screen, so two labels over things a few metres
apart overlap once the camera is far enough. The scene's overview camera (the whole floor)
is the farthest one the dashboard sets; here each label's box is estimated on screen at that
camera and the label is put above, beside or below its point, wherever it meets no label
placed before it; one that fits nowhere becomes a line of the label it meets. Closer cameras
only spread the labels further apart.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

# viser's screen-size labels: a 12 px em at font_screen_scale 1 in an 800 px high viewport,
# and the same share of the viewport at any other height (its label renderer says so).
EM_PX = 12.0
REFERENCE_VIEWPORT_PX = 800.0
CHAR_EM = 0.55  # a character's mean advance, in em (digits, lower case, '-'; measured 0.49)
LINE_EM = 1.25  # a line's height, in em
PAD_EM = 0.6  # padding and a small gap between two labels, in em
MAX_LINES = 4  # a merged label lists at most this many lines, the last "+k more"
OVERVIEW_FOV_RAD = math.radians(75.0)  # viser's default vertical field of view


@dataclass(frozen=True, slots=True)
class Overview:
    """The overview camera, as the decluttering needs it."""

    m_per_px: float  # [m] at the look-at point, per label pixel
    elevation_rad: float  # [rad] of the camera above the floor, seen from the look-at point

    @staticmethod
    def of(distance_m: float, height_m: float, fov_rad: float = OVERVIEW_FOV_RAD) -> Overview:
        """The camera `distance_m` from its look-at point, `height_m` above it."""
        m_per_px = 2.0 * distance_m * math.tan(fov_rad / 2.0) / REFERENCE_VIEWPORT_PX
        return Overview(m_per_px, math.asin(min(1.0, max(1e-3, height_m / distance_m))))


Anchor = Literal["bottom-center", "top-center", "center-left", "center-right"]
ANCHORS: tuple[Anchor, ...] = ("bottom-center", "center-left", "center-right", "top-center")
"""Where a label may sit, in viser's terms (the label's point that is at the item's point):
above the point first, then right of it, left of it, below it."""


@dataclass(frozen=True, slots=True)
class LabelItem:
    """One label to show: `text` at the point (x, y, z) [m], world frame (z up)."""

    key: str
    text: str
    x: float
    y: float
    z: float
    font_scale: float = 1.0  # viser's font_screen_scale


@dataclass(frozen=True, slots=True)
class LabelGroup:
    """Labels shown as one: the text of each on its own line, at the first one's point."""

    keys: tuple[str, ...]
    text: str
    x: float
    y: float
    z: float
    anchor: Anchor
    font_scale: float


@dataclass(slots=True)
class _Box:
    keys: list[str]
    texts: list[str]
    x: float
    y_screen: float  # [m] the point, as a floor distance along the view
    item: LabelItem
    anchor: Anchor

    def extent(self, overview: Overview) -> tuple[float, float, float, float]:
        """(x0, x1, y0, y1) [m]: the label's box on screen at the overview camera, in floor
        metres (screen y as the floor distance that covers as many pixels)."""
        em_m = EM_PX * self.item.font_scale * overview.m_per_px
        lines = _shown(self.texts)
        w = (max(len(t) for t in lines) * CHAR_EM + PAD_EM) * em_m
        h = (len(lines) * LINE_EM + PAD_EM) * em_m / math.sin(overview.elevation_rad)
        x, y = self.x, self.y_screen
        if self.anchor == "bottom-center":
            return (x - w / 2, x + w / 2, y, y + h)
        if self.anchor == "top-center":
            return (x - w / 2, x + w / 2, y - h, y)
        if self.anchor == "center-left":
            return (x, x + w, y - h / 2, y + h / 2)
        return (x - w, x, y - h / 2, y + h / 2)


def extent(group: LabelGroup, overview: Overview) -> tuple[float, float, float, float]:
    """(x0, x1, y0, y1) [m]: where a drawn label lies on screen at the overview camera."""
    cot = 1.0 / math.tan(overview.elevation_rad)
    item = LabelItem(group.keys[0], "", group.x, group.y, group.z, group.font_scale)
    box = _Box(list(group.keys), group.text.split("\n"), group.x, group.y + group.z * cot, item,
               group.anchor)  # fmt: skip
    return box.extent(overview)


def _shown(texts: Sequence[str]) -> list[str]:
    if len(texts) <= MAX_LINES:
        return list(texts)
    return [*texts[: MAX_LINES - 1], f"+{len(texts) - MAX_LINES + 1} more"]


def _overlap(a: tuple[float, ...], b: tuple[float, ...]) -> bool:
    return a[0] < b[1] and b[0] < a[1] and a[2] < b[3] and b[2] < a[3]


@dataclass(frozen=True, slots=True)
class Marker:
    """Something of a constant size on screen that labels must not cover: a disc of
    `size_px` [px] at the point (x, y, z) [m]."""

    x: float
    y: float
    z: float
    size_px: float


def _marker_extent(m: Marker, overview: Overview) -> tuple[float, float, float, float]:
    cot = 1.0 / math.tan(overview.elevation_rad)
    half = 0.5 * m.size_px * overview.m_per_px
    y = m.y + m.z * cot
    half_y = half / math.sin(overview.elevation_rad)
    return (m.x - half, m.x + half, y - half_y, y + half_y)


Extent = tuple[float, float, float, float]


class _Grid:
    """Boxes by the cells of a square grid that their extents cover, so that a query looks at
    the boxes nearby only."""

    def __init__(self, cell_m: float) -> None:
        self.cell_m = cell_m
        self.cells: dict[tuple[int, int], list[int]] = {}
        self.extents: dict[int, Extent] = {}

    def _cells(self, ext: Extent) -> list[tuple[int, int]]:
        c = self.cell_m
        i0, i1 = math.floor(ext[0] / c), math.floor(ext[1] / c)
        j0, j1 = math.floor(ext[2] / c), math.floor(ext[3] / c)
        return [(i, j) for i in range(i0, i1 + 1) for j in range(j0, j1 + 1)]

    def add(self, key: int, ext: Extent) -> None:
        self.extents[key] = ext
        for cell in self._cells(ext):
            self.cells.setdefault(cell, []).append(key)

    def remove(self, key: int) -> None:
        ext = self.extents.pop(key)
        for cell in self._cells(ext):
            self.cells[cell].remove(key)

    def hits(self, ext: Extent) -> list[int]:
        """The boxes that overlap `ext`, in the order they were first added."""
        near = {k for cell in self._cells(ext) for k in self.cells.get(cell, ())}
        return sorted(k for k in near if _overlap(self.extents[k], ext))


def declutter(
    items: Sequence[LabelItem],
    overview: Overview,
    previous: Mapping[str, Anchor] | None = None,
    markers: Sequence[Marker] = (),
) -> list[LabelGroup]:
    """The labels to draw, so that no two overlap at the overview camera, nor cover a marker.
    In the order of `items`, each label takes the first free place of: above its point, the
    place it had in `previous` (so that labels do not hop about), the other ANCHORS; where
    none is free, it joins the earliest label it meets above its point, as a line of that
    one (and a label that grew is merged again with any it now meets). A grid of cells about
    a label's size keeps each look-up to the labels nearby."""
    cot = 1.0 / math.tan(overview.elevation_rad)
    before = previous or {}
    cell_m = 10.0 * EM_PX * overview.m_per_px
    clear = _Grid(cell_m)
    for k, m in enumerate(markers):
        clear.add(k, _marker_extent(m, overview))
    placed = _Grid(cell_m)
    boxes: dict[int, _Box] = {}  # by the order they were placed in
    for n, item in enumerate(items):
        y_screen = item.y + item.z * cot
        old = before.get(item.key)
        order = tuple(dict.fromkeys([ANCHORS[0], *([old] if old in ANCHORS else []), *ANCHORS]))
        for anchor in order:
            box = _Box([item.key], [item.text], item.x, y_screen, item, anchor)
            ext = box.extent(overview)
            if not placed.hits(ext) and not clear.hits(ext):
                boxes[n] = box
                placed.add(n, ext)
                break
        else:
            first = _Box([item.key], [item.text], item.x, y_screen, item, order[0])
            met = placed.hits(first.extent(overview))
            if not met:  # only markers in the way: better over a marker than not at all
                boxes[n] = first
                placed.add(n, first.extent(overview))
                continue
            into = met[0]
            boxes[into].keys.append(item.key)
            boxes[into].texts.append(item.text)
            _settle(boxes, placed, into, overview)
    return [
        LabelGroup(
            tuple(b.keys),
            "\n".join(_shown(b.texts)),
            b.item.x,
            b.item.y,
            b.item.z,
            b.anchor,
            b.item.font_scale,
        )
        for _, b in sorted(boxes.items())
    ]


def _settle(boxes: dict[int, _Box], placed: _Grid, grown: int, overview: Overview) -> None:
    """A label that grew may now meet another: merge those into the earlier one, again."""
    while True:
        placed.remove(grown)
        ext = boxes[grown].extent(overview)
        placed.add(grown, ext)
        others = [k for k in placed.hits(ext) if k != grown]
        if not others:
            return
        first, second = min(others[0], grown), max(others[0], grown)
        boxes[first].keys.extend(boxes[second].keys)
        boxes[first].texts.extend(boxes[second].texts)
        placed.remove(second)
        del boxes[second]
        grown = first
