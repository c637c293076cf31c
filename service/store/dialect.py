"""The SQL that differs between SQLite and PostgreSQL, named once: each reader that needs
one of these asks the connection's dialect (`dialect_of`) rather than testing the backend.

What differs only in spelling (placeholders, planner hints, DDL types) is rewritten by
`service.store.postgres` for every statement; what differs in meaning (JSON functions,
booleans as numbers, integer casts, two-argument MIN and MAX, triggers) is built here.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Dialect:
    """How one SQL engine spells the expressions the history's readers build."""

    name: str  # "sqlite" or "postgresql"

    @property
    def postgres(self) -> bool:
        return self.name == "postgresql"

    def num(self, boolean: str) -> str:
        """A boolean expression as 0 or 1, to sum or multiply (SQLite's booleans are)."""
        return f"CAST(({boolean}) AS INTEGER)" if self.postgres else f"({boolean})"

    def trunc(self, number: str) -> str:
        """A number truncated towards zero to an integer (PostgreSQL's CAST rounds)."""
        if self.postgres:
            return f"CAST(trunc({number}) AS BIGINT)"
        return f"CAST({number} AS INTEGER)"

    def greatest(self, a: str, b: str) -> str:
        """The larger of two values (SQLite's MAX with two arguments)."""
        return f"GREATEST({a}, {b})" if self.postgres else f"MAX({a}, {b})"

    def least(self, a: str, b: str) -> str:
        """The smaller of two values (SQLite's MIN with two arguments)."""
        return f"LEAST({a}, {b})" if self.postgres else f"MIN({a}, {b})"

    def instr(self, text: str, part: str) -> str:
        """The 1-based position of `part` in `text`, 0 when absent."""
        return f"strpos({text}, {part})" if self.postgres else f"instr({text}, {part})"

    def json_valid(self, text: str) -> str:
        """Whether a TEXT column holds valid JSON (false for NULL)."""
        if self.postgres:
            return f"ontime_json_valid({text})"
        return f"json_valid({text})"

    def json_text(self, json: str, key: str) -> str:
        """The member `key` of a JSON object, as text (NULL when absent)."""
        if self.postgres:
            return f"(({json})::jsonb ->> '{key}')"
        return f"json_extract({json}, '$.{key}')"

    def json_number(self, json: str, key: str) -> str:
        """The member `key` of a JSON object, as a number (NULL when absent)."""
        if self.postgres:
            return f"CAST(({json})::jsonb ->> '{key}' AS DOUBLE PRECISION)"
        return f"json_extract({json}, '$.{key}')"

    def json_elements(self, text: str) -> str:
        """A FROM item: the elements of the JSON array in `text`, each as the column
        `value` (none when the text is not valid JSON)."""
        if self.postgres:
            valid = f"{self.json_valid(text)} AND jsonb_typeof(({text})::jsonb) = 'array'"
            return f"jsonb_array_elements(CASE WHEN {valid} THEN ({text})::jsonb END) AS value"
        return f"json_each(CASE WHEN json_valid({text}) THEN {text} END)"

    def nulls_first(self, column: str) -> str:
        """An ascending ORDER BY term with NULL first (SQLite's order; PostgreSQL puts
        NULL last)."""
        return f"{column} NULLS FIRST" if self.postgres else column

    @property
    def false(self) -> str:
        """A condition that never holds."""
        return "false" if self.postgres else "0"

    def trigger(self, name: str, event: str, when: str, statements: list[str]) -> list[str]:
        """The statements that create a row trigger running `statements` after `event`
        (as "INSERT ON missions") when `when` holds."""
        body = "; ".join(statements)
        if not self.postgres:
            return [
                f"CREATE TRIGGER {name} AFTER {event} FOR EACH ROW WHEN {when} BEGIN {body}; END"
            ]
        return [
            f"CREATE OR REPLACE FUNCTION {name}() RETURNS trigger LANGUAGE plpgsql AS "
            f"$body$ BEGIN {body}; RETURN NULL; END $body$",
            f"CREATE TRIGGER {name} AFTER {event} FOR EACH ROW WHEN ({when}) "
            f"EXECUTE FUNCTION {name}()",
        ]

    def drop_trigger(self, name: str, table: str) -> str:
        if self.postgres:
            return f"DROP TRIGGER IF EXISTS {name} ON {table}"
        return f"DROP TRIGGER IF EXISTS {name}"


SQLITE = Dialect("sqlite")
POSTGRES = Dialect("postgresql")


def dialect_of(conn: object) -> Dialect:
    """The dialect of a connection of the history (SQLite's for a plain sqlite3 one)."""
    dialect: Dialect = getattr(conn, "dialect", SQLITE)
    return dialect
