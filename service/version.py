"""The installed package's version, as the app and the command line report it."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version


def package_version() -> str:
    """The version of the installed `ontime` distribution ("0+unknown" in a bare source tree)."""
    try:
        return version("ontime")
    except PackageNotFoundError:  # a source tree that is not installed
        return "0+unknown"
