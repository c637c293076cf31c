"""The dashboard's colours and labels per status, and the panel's stylesheet (static/)."""

from __future__ import annotations

from functools import cache
from importlib.resources import files

from web.state import Status

STATUS_RGB: dict[Status, tuple[int, int, int]] = {
    "on_plan": (34, 160, 80),
    "catching_up": (37, 99, 235),
    "held": (234, 160, 8),
    "late": (220, 38, 38),
    "idle": (148, 156, 168),
}
STATUS_LABEL: dict[Status, str] = {
    "on_plan": "on plan",
    "catching_up": "catching up",
    "held": "waiting / bypassing",
    "late": "margin negative",
    "idle": "idle",
}


def css_rgb(rgb: tuple[int, int, int]) -> str:
    return "rgb({}, {}, {})".format(*rgb)


@cache
def stylesheet() -> str:
    """The panel's CSS: the static file, then the status colours of STATUS_RGB."""
    static = files("web").joinpath("static/dashboard.css").read_text(encoding="utf-8")
    colours = "\n".join(
        f".ontime-status-{status} {{ background: {css_rgb(rgb)}; }}"
        for status, rgb in STATUS_RGB.items()
    )
    return f"{static}\n:root {{ --ontime-late: {css_rgb(STATUS_RGB['late'])}; }}\n{colours}\n"
