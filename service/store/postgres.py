"""The history on PostgreSQL (psycopg 3): a connection that takes the store's SQL as SQLite
spells it, and the same numbered migrations, translated.

The readers write SQLite's SQL; what differs only in spelling is rewritten here, once per
distinct statement (`translate`): `?` and `:name` placeholders become psycopg's `%s` and
`%(name)s`; SQLite's planner hints (`INDEXED BY`, a unary `+` on a column, `CROSS JOIN`
to fix the join order) are dropped, as PostgreSQL plans by its statistics. The schema is
built by the very steps of `service.store.db.MIGRATIONS`, each translated (`ddl`): an
AUTOINCREMENT key is an identity column, REAL is DOUBLE PRECISION, BLOB is BYTEA, TEXT
compares byte by byte as SQLite's does (COLLATE "C"), and the tables SQLite gives an
implicit `rowid` that the readers use (telemetry, deliveries) get it as a column. The
rollups' triggers are built for PostgreSQL by `service.store.rollup_schema` itself, and
the version is kept in the table `ontime_schema` in place of `PRAGMA user_version`.

psycopg is an optional dependency (`ontime[postgresql]`), imported when a PostgreSQL
history is opened.
"""

from __future__ import annotations

import functools
import re
from collections.abc import Callable, Iterable, Sequence
from typing import TYPE_CHECKING, Any, ClassVar
from urllib.parse import urlsplit, urlunsplit

from service.store import rollup_schema
from service.store.db import MIGRATIONS, SCHEMA_VERSION, DatabaseUnusable, Params
from service.store.dialect import POSTGRES, Dialect

if TYPE_CHECKING:
    import psycopg

# the steps of MIGRATIONS that PostgreSQL takes from elsewhere: the rollups' (its triggers)
_ROLLUP_STEP = MIGRATIONS.index(tuple(rollup_schema.migration()))
# tables whose implicit SQLite rowid the readers use (order, paging, deletion by it)
ROWID_TABLES = ("telemetry", "deliveries")
_LOCK = 7_151_001  # the advisory lock that serialises two migrating processes

# PostgreSQL 15 has no json_valid (16 has IS JSON): a cast that fails is invalid JSON
JSON_VALID = (
    "CREATE OR REPLACE FUNCTION ontime_json_valid(t TEXT) RETURNS BOOLEAN "
    "LANGUAGE plpgsql IMMUTABLE AS $body$ BEGIN PERFORM t::jsonb; RETURN t IS NOT NULL; "
    "EXCEPTION WHEN others THEN RETURN false; END $body$"
)


class PgRow(tuple[Any, ...]):
    """A row read by position or by column name, as `sqlite3.Row` is."""

    __slots__ = ()
    _index: ClassVar[dict[str, int]] = {}

    def __getitem__(self, key: Any) -> Any:
        if isinstance(key, str):
            return tuple.__getitem__(self, self._index[key])
        return tuple.__getitem__(self, key)

    def keys(self) -> list[str]:
        return list(self._index)


def _row_factory(cursor: psycopg.Cursor[PgRow]) -> Callable[[Sequence[object]], PgRow]:
    names = [c.name for c in cursor.description or ()]
    cls = type("Row", (PgRow,), {"__slots__": (), "_index": {n: i for i, n in enumerate(names)}})
    return cls


_STRING = re.compile(r"'(?:[^']|'')*'|\$body\$.*?\$body\$", re.S)
_HINTS = (
    (re.compile(r"\s+INDEXED BY \w+"), ""),
    (re.compile(r"(?<=[\s(])\+(?=[A-Za-z_])"), ""),  # `+m.status`: not by that index
    (re.compile(r"\bCROSS JOIN\b"), "JOIN"),
)
_NAMED = re.compile(r"(?<![:\w]):([A-Za-z_]\w*)")


@functools.lru_cache(maxsize=4096)
def translate(sql: str, named: bool) -> str:
    """The statement `sql` (SQLite's spelling, with parameters) in psycopg's: its planner
    hints dropped, `%` doubled, and `?` (or `:name` when `named`) as psycopg's placeholders;
    string literals are left as they are."""
    out: list[str] = []
    at = 0
    for m in _STRING.finditer(sql):
        out.append(_code(sql[at : m.start()], named))
        out.append(m.group(0).replace("%", "%%"))
        at = m.end()
    out.append(_code(sql[at:], named))
    return "".join(out)


def _code(part: str, named: bool) -> str:
    for pattern, repl in _HINTS:
        part = pattern.sub(repl, part)
    part = part.replace("%", "%%")
    if named:
        return _NAMED.sub(r"%(\1)s", part)
    return part.replace("?", "%s")


def _hints_only(sql: str) -> str:
    for pattern, repl in _HINTS:
        sql = pattern.sub(repl, sql)
    return sql


# The writer's transaction control that can wait for the next statement without
# parameters: sent with it in one round trip ("RELEASE job; SAVEPOINT job"), so that a job
# of one statement costs two round trips, not three.
_DEFERRED = frozenset({"BEGIN", "RELEASE job"})


class PgConnection:
    """A psycopg connection in autocommit mode (the writer says BEGIN and COMMIT, as it
    does to SQLite), taking the store's SQL."""

    dialect: Dialect = POSTGRES

    def __init__(self, conn: psycopg.Connection[PgRow]) -> None:
        import psycopg

        self._conn = conn
        self.cursor_type: type = psycopg.Cursor
        self.total_changes = 0  # rows inserted, updated or deleted by the statements run
        self._pending: list[str] = []  # deferred transaction control, in order

    # Any: psycopg's cursor, or None for a deferred BEGIN or RELEASE, which the writer alone
    # sends and never reads
    def execute(self, sql: str, parameters: Params | None = None, /) -> Any:
        if parameters is None or (not isinstance(parameters, dict) and len(parameters) == 0):
            if sql in _DEFERRED:
                self._pending.append(sql)
                return None
            cursor = self._conn.execute("; ".join([*self._pending, _hints_only(sql)]))
            if self._pending:
                self._pending.clear()
                while cursor.nextset():  # to the statement's own result, the last
                    pass
        else:
            self._flush()
            cursor = self._conn.execute(
                translate(sql, isinstance(parameters, dict)), _params(parameters)
            )
        self._count(cursor)
        return cursor

    def _flush(self) -> None:
        if self._pending:
            self._conn.execute("; ".join(self._pending))
            self._pending.clear()

    def executemany(self, sql: str, parameters: Iterable[Params], /) -> psycopg.Cursor[PgRow]:
        rows = [_params(p) for p in parameters]
        self._flush()
        cursor = self._conn.cursor()
        if rows:
            cursor.executemany(translate(sql, isinstance(rows[0], dict)), rows)
            self._count(cursor)
        return cursor

    def _count(self, cursor: psycopg.Cursor[PgRow]) -> None:
        status = cursor.statusmessage or ""
        if status.startswith(("INSERT", "UPDATE", "DELETE")) and cursor.rowcount > 0:
            self.total_changes += cursor.rowcount

    def copy_rows(
        self, table: str, columns: Sequence[str], rows: Iterable[Sequence[object]]
    ) -> None:
        """Append `rows` to `table` through COPY (a bulk load: many rows per round trip)."""
        names = ", ".join(columns)
        with (
            self._conn.cursor() as cursor,
            cursor.copy(f"COPY {table} ({names}) FROM STDIN") as copy,
        ):
            for row in rows:
                copy.write_row(row)
                self.total_changes += 1

    @property
    def lost(self) -> bool:
        """Whether the connection to the server is gone (the server restarted, the backend
        was terminated, the network broke): a new one is needed."""
        return bool(self._conn.broken or self._conn.closed)

    def close(self) -> None:
        self._pending.clear()  # a transaction never committed is rolled back by the server
        self._conn.close()


def _params(p: Params) -> Params:
    if isinstance(p, dict):
        return p
    return [bytes(v) if isinstance(v, memoryview) else v for v in p]


def shown(url: str) -> str:
    """The URL without its password, to name in a message or a log."""
    parts = urlsplit(url)
    if parts.password is None:
        return url
    host = parts.hostname or ""
    user = parts.username or ""
    port = f":{parts.port}" if parts.port else ""
    return urlunsplit(parts._replace(netloc=f"{user}:***@{host}{port}"))


def connect(url: str) -> PgConnection:
    """Connect to the PostgreSQL database `url` and bring its schema up to date; raise
    `DatabaseUnusable` naming what is wrong (psycopg missing, no server, no database)."""
    try:
        import psycopg
    except ImportError as exc:
        raise DatabaseUnusable(
            f"--db {shown(url)} needs psycopg 3: install ontime with the PostgreSQL extra "
            "(pip install 'ontime[postgresql]')."
        ) from exc
    try:
        raw = psycopg.connect(url, autocommit=True, row_factory=_row_factory)
    except psycopg.Error as exc:
        said = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise DatabaseUnusable(
            f"--db {shown(url)}: cannot connect ({said}): check that PostgreSQL runs there "
            "and that the URL's host, port, user and database are right."
        ) from exc
    conn = PgConnection(raw)
    try:
        migrate(conn)
    except psycopg.Error as exc:
        conn.close()
        raise DatabaseUnusable(
            f"--db {shown(url)}: the schema cannot be brought up to date ({exc}): check the "
            "user's rights on the database (it creates tables, functions and triggers)."
        ) from exc
    except BaseException:
        conn.close()
        raise
    return conn


def steps(d: Dialect = POSTGRES) -> list[list[str]]:
    """The statements of each numbered migration, for PostgreSQL."""
    out: list[list[str]] = []
    for i, script in enumerate(MIGRATIONS):
        if i == _ROLLUP_STEP:
            out.append([JSON_VALID, *(ddl(s) for s in rollup_schema.migration(d))])
            continue
        statements = (
            list(script)
            if isinstance(script, tuple)
            else [s.strip() for s in script.split(";") if s.strip()]
        )
        out.append([ddl(s) for s in statements])
    return out


def ddl(statement: str) -> str:
    """A CREATE or ALTER TABLE of SQLite's in PostgreSQL's types (other statements as they
    are)."""
    head = statement.lstrip()[:12].upper()
    if not head.startswith(("CREATE TABLE", "ALTER TABLE")):
        return statement
    s = statement.replace(
        "INTEGER PRIMARY KEY AUTOINCREMENT", "BIGINT GENERATED BY DEFAULT AS IDENTITY PRIMARY KEY"
    )
    s = re.sub(r"\bREAL\b", "DOUBLE PRECISION", s)
    s = re.sub(r"\bBLOB\b", "BYTEA", s)
    s = re.sub(r"\bTEXT\b", 'TEXT COLLATE "C"', s)
    s = s.replace("WITHOUT ROWID", "")
    for table in ROWID_TABLES:
        s = re.sub(
            rf"^(\s*CREATE TABLE {table} \()",
            r"\1 rowid BIGINT GENERATED BY DEFAULT AS IDENTITY NOT NULL UNIQUE,",
            s,
        )
    return s


def migrate(conn: PgConnection) -> int:
    """Apply the migrations past the database's version; return the version reached."""
    conn.execute("CREATE TABLE IF NOT EXISTS ontime_schema (version INTEGER NOT NULL)")
    conn.execute("BEGIN")
    try:
        conn.execute(f"SELECT pg_advisory_xact_lock({_LOCK})")
        row = conn.execute("SELECT version FROM ontime_schema").fetchone()
        version = 0 if row is None else int(row[0])
        if version > SCHEMA_VERSION:
            raise DatabaseUnusable(
                f"The database has schema version {version}, newer than this ontime "
                f"({SCHEMA_VERSION}): use a newer ontime or another --db database."
            )
        for target, statements in enumerate(steps()[version:], start=version + 1):
            for statement in statements:
                conn.execute(statement)
            conn.execute("DELETE FROM ontime_schema")
            conn.execute("INSERT INTO ontime_schema (version) VALUES (?)", (target,))
        conn.execute("COMMIT")
    except BaseException:
        conn.execute("ROLLBACK")
        raise
    return SCHEMA_VERSION


def check_database(url: str) -> None:
    """Connect to `url`, bring its schema up to date and close; raise `DatabaseUnusable`
    with one sentence naming what is wrong."""
    connect(url).close()
