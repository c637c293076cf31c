"""`ontime db copy`: move a run's history from its SQLite file into PostgreSQL."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any


def add_parser(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser("db", help="the history's database")
    dbsub = p.add_subparsers(dest="db_command", metavar="DB_COMMAND", required=True)
    c: argparse.ArgumentParser = dbsub.add_parser(
        "copy",
        help="copy an SQLite history into an empty PostgreSQL database",
        description=(
            "Copy every row of the SQLite history --from (brought up to this version's "
            "schema first, as `ontime serve` would) into the PostgreSQL database --to, which "
            "must hold no history yet; then serve with --db set to that URL."
        ),
    )
    c.add_argument("--from", dest="source", required=True, help="the SQLite history file")
    c.add_argument("--to", dest="target", required=True, help="postgresql://user@host:port/dbname")
    c.set_defaults(handler=_copy)


def _copy(args: argparse.Namespace) -> int:
    from service.store.copy import copy_history
    from service.store.db import DatabaseUnusable
    from service.store.location import is_postgres
    from service.store.postgres import shown

    if not is_postgres(args.target):
        print(
            f"ontime db copy: --to {args.target!r} must be a PostgreSQL URL, as in "
            "postgresql://user@127.0.0.1:5432/ontime.",
            file=sys.stderr,
        )
        return 2
    try:
        copied = copy_history(Path(args.source), args.target)
    except DatabaseUnusable as exc:
        print(f"ontime db copy: {exc}", file=sys.stderr)
        return 1
    total = sum(copied.rows.values())
    parts = ", ".join(f"{t} {n}" for t, n in copied.rows.items() if n)
    print(f"copied {total} rows into {shown(args.target)} ({parts or 'an empty history'})")
    return 0
