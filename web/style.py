"""The dashboard's colours and labels per status (as CSS and as line colours), and the
panel's stylesheet (static/)."""

from __future__ import annotations

from functools import cache
from importlib.resources import files

import numpy as np

from web.track import Status

STATUS_RGB: dict[Status, tuple[int, int, int]] = {
    "on_plan": (34, 160, 80),
    "catching_up": (37, 99, 235),
    "held": (234, 160, 8),
    "late": (220, 38, 38),
    "idle": (148, 156, 168),
}
ZONE_RAMP_RGB: tuple[tuple[int, int, int], ...] = (
    (255, 255, 204), (254, 217, 118), (253, 141, 60), (227, 26, 28), (128, 0, 38),
)  # fmt: skip
"""The zone layer's sequential scale (ColorBrewer's YlOrRd), from no obstacles to many:
pale where the floor is quiet, dark red where obstacles are."""
STATUS_LABEL: dict[Status, str] = {
    "on_plan": "on plan",
    "catching_up": "catching up",
    "held": "waiting / bypassing",
    "late": "margin negative",
    "idle": "idle",
}


def linear_rgb(rgb: tuple[int, int, int]) -> tuple[int, int, int]:
    """The colour to give a line so that it shows as `rgb` (sRGB): three.js takes vertex
    colours as linear and encodes them to sRGB on screen, which washes sRGB values out."""

    def channel(c: int) -> int:
        v = c / 255.0
        lin = v / 12.92 if v <= 0.04045 else ((v + 0.055) / 1.055) ** 2.4
        return round(255.0 * lin)

    r, g, b = rgb
    return (channel(r), channel(g), channel(b))


LINE_STATUS_RGB: dict[Status, tuple[int, int, int]] = {
    s: linear_rgb(rgb) for s, rgb in STATUS_RGB.items()
}
# The statuses as indices into colour tables: a fleet's colours in one lookup.
STATUS_INDEX: dict[Status, int] = {s: i for i, s in enumerate(STATUS_RGB)}
STATUS_TABLE = np.array(list(STATUS_RGB.values()), dtype=np.uint8)
LINE_STATUS_TABLE = np.array([LINE_STATUS_RGB[s] for s in STATUS_RGB], dtype=np.uint8)


def css_rgb(rgb: tuple[int, int, int]) -> str:
    return "rgb({}, {}, {})".format(*rgb)


@cache
def stylesheet() -> str:
    """The panel's CSS: the static file, then the status colours of STATUS_RGB and the zone
    layer's colour ramp."""
    static = files("web").joinpath("static/dashboard.css").read_text(encoding="utf-8")
    colours = "\n".join(
        f".ontime-status-{status} {{ background: {css_rgb(rgb)}; }}"
        for status, rgb in STATUS_RGB.items()
    )
    ramp = ", ".join(css_rgb(rgb) for rgb in ZONE_RAMP_RGB)
    return (
        f"{static}\n:root {{ --ontime-late: {css_rgb(STATUS_RGB['late'])}; }}\n{colours}\n"
        f".ontime-zone-ramp {{ background: linear-gradient(to right, {ramp}); }}\n"
    )
