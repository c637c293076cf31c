"""Where the history is (an SQLite file's path or a PostgreSQL URL), told apart once, and
the check that the history there can be used, whichever database it is."""

from __future__ import annotations

from pathlib import Path
from typing import TypeGuard

from service.store import db, postgres

Location = Path | str
"""Where the history is: an SQLite file's path, or a PostgreSQL URL."""

PG_SCHEMES = ("postgresql://", "postgres://")


def location_of(text: str | Path) -> Location:
    """`--db`'s value: a PostgreSQL URL as it is, anything else the path of a file."""
    return text if is_postgres(text) else Path(text)


def is_postgres(location: Location) -> TypeGuard[str]:
    """Whether `location` is a PostgreSQL URL (a path never is, whatever its text)."""
    return isinstance(location, str) and location.startswith(PG_SCHEMES)


def check_database(location: Location) -> None:
    """Open the history at `location` (an SQLite file, created if absent, or a PostgreSQL
    URL), bring it up to date and, for a file, take its write lock once; raise
    `DatabaseUnusable` with one sentence naming what is wrong."""
    if is_postgres(location):
        postgres.check_database(location)
    else:
        db.check_file(Path(location))
