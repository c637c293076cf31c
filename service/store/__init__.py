"""The history (an SQLite file, or PostgreSQL): the schema and its migrations, the one writer,
typed records, crud."""

from service.store.db import (
    MIGRATIONS,
    SCHEMA_VERSION,
    DatabaseUnusable,
    connect,
    dumps,
    loads,
    migrate,
)
from service.store.location import check_database
from service.store.writer import Store

__all__ = [
    "MIGRATIONS",
    "SCHEMA_VERSION",
    "DatabaseUnusable",
    "Store",
    "check_database",
    "connect",
    "dumps",
    "loads",
    "migrate",
]
