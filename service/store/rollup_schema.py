"""The lateness rollups' tables and the triggers that keep them equal to the missions.

GET /history/lateness sums over the missions that ended in a window. The rollups hold
those sums per robot and per bucket of ended time, at the spans of SPANS_S (a day, an
hour, five minutes), so that a window reads a few buckets of each span and the missions
of its ragged ends, not every mission in it. SQLite's triggers keep them: each mission
row that is ended (its status in ENDED) adds its part to its bucket of every span when it
is written and takes it back when it is rewritten or deleted; an `obstacle_cleared` event
adds its delay to its mission's bucket while the mission is ended. So every write path
(the fleet, the recovery at start, the retention job) keeps them, with no code of its
own: the counts exactly, the sums up to the order of float additions. A bulk load drops
the triggers (`suspend`) and sums the tables afresh at its end (`refill`). A mission
whose `ended_unix` is NULL counts in span 0 (read only when the window is unbounded on
both sides, as the missions' own filter reads it).

This SQL is schema version 7's, as its triggers were created in every file: a change to
it needs a migration that drops the triggers and runs `refill`.

The tables (zone_key: '' for no zone, '=' and the zone's name otherwise, a key that is
never NULL):
- lateness_rollup: per robot, the missions ended, the completed ones, those late (more
  than LATE_OVER_S), and the completed ones' lateness summed (NULL as 0) [s];
- cause_rollup: per robot, cause and zone, the completed missions' cause entries, their
  shares of the lateness and their delays [s];
- zone_rollup: per robot and zone, the completed missions with a cause in the zone;
- delay_rollup: per robot and delay cause (wait, bypass, or the action itself), the
  obstacle_cleared events of ended missions and their delays [s].
"""

from __future__ import annotations

from typing import Protocol

from service.store.dialect import SQLITE, Dialect, dialect_of

SPANS_S = (86400, 3600, 300)  # [s] each a multiple of the next
ENDED_SQL = "('cancelled', 'completed', 'failed', 'interrupted')"  # fleet.status.ENDED
LATE_OVER_S = 0.1  # [s] alerts.ON_TIME_TOLERANCE_S, as this schema version wrote it

# every span, and span 0 (a NULL ended time), as a table `s`
_SPANS = "(" + " UNION ALL ".join(f"SELECT {x} AS span" for x in (*SPANS_S, 0)) + ") s"


def bucket_sql(unix: str, span: str, d: Dialect = SQLITE) -> str:
    """floor(unix / span) in SQL, exact at the edges: a quotient rounded up to the next
    integer is corrected against the multiple itself."""
    q = d.trunc(f"{unix} / {span}")
    return f"({q} - {d.num(f'{q} * {span} > {unix}')} + {d.num(f'({q} + 1) * {span} <= {unix}')})"


def _bucket(unix: str, d: Dialect) -> str:
    return f"CASE WHEN s.span = 0 THEN 0 ELSE {bucket_sql(unix, 's.span', d)} END"


def _on_span(unix: str) -> str:
    return f"((s.span = 0) = ({unix} IS NULL))"


def _zone_key(value: str, d: Dialect) -> str:
    zone = d.json_text(value, "zone")
    return f"CASE WHEN {zone} IS NULL THEN '' ELSE '=' || {zone} END"


def _causes(row: str, d: Dialect) -> str:
    return d.json_elements(f"{row}.causes_json")


def _cause(d: Dialect) -> str:
    return d.json_text("value", "cause")


def _share(d: Dialect) -> str:
    return f"COALESCE({d.json_number('value', 'lateness_share_s')}, 0.0)"


def _cause_delay(d: Dialect) -> str:
    return f"COALESCE({d.json_number('value', 'delay_s')}, 0.0)"


def _delay_of(e: str, d: Dialect) -> str:
    """An obstacle_cleared event's delay cause (fleet.reports.delay_cause) and delay [s]."""
    action = f"COALESCE({d.json_text(f'{e}.data_json', 'action')}, '')"
    return (
        f"CASE WHEN {action} = 'wait' THEN 'wait' WHEN substr({action}, 1, 6) = 'bypass' "
        f"THEN 'bypass' ELSE {action} END AS cause, "
        f"COALESCE({d.json_number(f'{e}.data_json', 'delay_s')}, 0.0) AS delay_s"
    )


def _upsert(table: str, keys: str, sums: str) -> str:
    sets = ", ".join(f"{c} = {table}.{c} + excluded.{c}" for c in sums.split(", "))
    return f"ON CONFLICT (span, bucket, robot_id{keys}) DO UPDATE SET {sets}"


def _mission_part(row: str, sign: str, when: str, d: Dialect) -> list[str]:
    """The statements that add (sign 1) or take back (sign -1) mission `row`'s part, when
    `when` holds."""
    done = f"({row}.status = 'completed')"
    key = f"s.span, {_bucket(f'{row}.ended_unix', d)}, {row}.robot_id"
    where = f"WHERE {_on_span(f'{row}.ended_unix')} AND {when}"
    cause = _cause(d)
    return [
        f"INSERT INTO lateness_rollup (span, bucket, robot_id, missions, completed, late, "
        f"lateness_s) SELECT {key}, {sign}, {sign} * {d.num(done)}, "
        f"{sign} * {d.num(f'{done} AND COALESCE({row}.lateness_s, 0.0) > {LATE_OVER_S}')}, "
        f"{sign} * CASE WHEN {done} THEN COALESCE({row}.lateness_s, 0.0) ELSE 0.0 END "
        f"FROM {_SPANS} {where} "
        + _upsert("lateness_rollup", "", "missions, completed, late, lateness_s"),
        f"INSERT INTO cause_rollup (span, bucket, robot_id, cause, zone_key, entries, share_s, "
        f"delay_s) SELECT {key}, c.cause, c.zone_key, {sign} * c.n, {sign} * c.share_s, "
        f"{sign} * c.delay_s FROM {_SPANS}, (SELECT {cause} AS cause, "
        f"{_zone_key('value', d)} AS zone_key, COUNT(*) AS n, SUM({_share(d)}) AS share_s, "
        f"SUM({_cause_delay(d)}) AS delay_s FROM {_causes(row, d)} WHERE {done} "
        f"AND {cause} IS NOT NULL GROUP BY 1, 2) AS c {where} "
        + _upsert("cause_rollup", ", cause, zone_key", "entries, share_s, delay_s"),
        f"INSERT INTO zone_rollup (span, bucket, robot_id, zone_key, missions) "
        f"SELECT {key}, z.zone_key, {sign} FROM {_SPANS}, (SELECT DISTINCT "
        f"{_zone_key('value', d)} AS zone_key FROM {_causes(row, d)} WHERE {done} "
        f"AND {cause} IS NOT NULL) AS z {where} "
        + _upsert("zone_rollup", ", zone_key", "missions"),
        f"INSERT INTO delay_rollup (span, bucket, robot_id, cause, events, delay_s) "
        f"SELECT {key}, d.cause, {sign} * d.n, {sign} * d.delay_s FROM {_SPANS}, "
        f"(SELECT cause, COUNT(*) AS n, SUM(delay_s) AS delay_s FROM (SELECT "
        f"{_delay_of('e', d)} FROM events e WHERE e.mission_id = {row}.id "
        f"AND e.kind = 'obstacle_cleared' AND {d.json_valid('e.data_json')}) AS ed "
        f"GROUP BY cause) AS d {where} " + _upsert("delay_rollup", ", cause", "events, delay_s"),
    ]


def _event_part(row: str, sign: str, d: Dialect) -> str:
    """Add (or take back) an obstacle_cleared event's delay to its mission, if ended."""
    return (
        f"INSERT INTO delay_rollup (span, bucket, robot_id, cause, events, delay_s) "
        f"SELECT s.span, {_bucket('m.ended_unix', d)}, m.robot_id, d.cause, {sign}, "
        f"{sign} * d.delay_s FROM missions m, {_SPANS}, (SELECT {_delay_of(row, d)}) AS d "
        f"WHERE m.id = {row}.mission_id AND m.status IN {ENDED_SQL} "
        f"AND {_on_span('m.ended_unix')} " + _upsert("delay_rollup", ", cause", "events, delay_s")
    )


def _tidy(row: str, d: Dialect) -> list[str]:
    """Drop the buckets of `row` that nothing counts in any more (by their key's prefix)."""
    keys = (
        f"(span, bucket, robot_id) IN (SELECT s.span, {_bucket(f'{row}.ended_unix', d)}, "
        f"{row}.robot_id FROM {_SPANS} WHERE {_on_span(f'{row}.ended_unix')})"
    )
    return [
        f"DELETE FROM lateness_rollup WHERE {keys} AND missions = 0",
        f"DELETE FROM cause_rollup WHERE {keys} AND entries = 0",
        f"DELETE FROM zone_rollup WHERE {keys} AND missions = 0",
        f"DELETE FROM delay_rollup WHERE {keys} AND events = 0",
    ]


def _backfill(d: Dialect) -> list[str]:
    """The rollups of the missions and events stored before this schema version."""
    ended = f"m.status IN {ENDED_SQL} AND {_on_span('m.ended_unix')}"
    done = "(m.status = 'completed')"
    key = f"s.span, {_bucket('m.ended_unix', d)}, m.robot_id"
    cause = _cause(d)
    causes = (
        f"missions m, {_causes('m', d)}, {_SPANS} WHERE {done} AND {ended} AND {cause} IS NOT NULL"
    )
    return [
        f"INSERT INTO lateness_rollup SELECT {key}, COUNT(*), SUM({d.num(done)}), "
        f"SUM({d.num(f'{done} AND COALESCE(m.lateness_s, 0.0) > {LATE_OVER_S}')}), "
        f"SUM(CASE WHEN {done} THEN COALESCE(m.lateness_s, 0.0) ELSE 0.0 END) "
        f"FROM missions m, {_SPANS} WHERE {ended} GROUP BY 1, 2, 3",
        f"INSERT INTO cause_rollup SELECT {key}, {cause}, {_zone_key('value', d)}, COUNT(*), "
        f"SUM({_share(d)}), SUM({_cause_delay(d)}) FROM {causes} GROUP BY 1, 2, 3, 4, 5",
        f"INSERT INTO zone_rollup SELECT {key}, {_zone_key('value', d)}, COUNT(DISTINCT m.id) "
        f"FROM {causes} GROUP BY 1, 2, 3, 4",
        f"INSERT INTO delay_rollup SELECT {key}, d.cause, COUNT(*), SUM(d.delay_s) "
        f"FROM (SELECT e.mission_id, {_delay_of('e', d)} FROM events e "
        f"WHERE e.kind = 'obstacle_cleared' AND {d.json_valid('e.data_json')}) AS d "
        f"JOIN missions m ON m.id = d.mission_id, {_SPANS} WHERE {ended} GROUP BY 1, 2, 3, 4",
    ]


def migration(d: Dialect = SQLITE) -> list[str]:
    """The statements of the schema version that adds the rollups, filled from what is
    stored (each statement whole: a trigger's body has `;` inside)."""
    tables = [
        "CREATE TABLE lateness_rollup (span INTEGER NOT NULL, bucket INTEGER NOT NULL, "
        "robot_id TEXT NOT NULL, missions INTEGER NOT NULL, completed INTEGER NOT NULL, "
        "late INTEGER NOT NULL, lateness_s REAL NOT NULL, "
        "PRIMARY KEY (span, bucket, robot_id)) WITHOUT ROWID",
        "CREATE TABLE cause_rollup (span INTEGER NOT NULL, bucket INTEGER NOT NULL, "
        "robot_id TEXT NOT NULL, cause TEXT NOT NULL, zone_key TEXT NOT NULL, "
        "entries INTEGER NOT NULL, share_s REAL NOT NULL, delay_s REAL NOT NULL, "
        "PRIMARY KEY (span, bucket, robot_id, cause, zone_key)) WITHOUT ROWID",
        "CREATE TABLE zone_rollup (span INTEGER NOT NULL, bucket INTEGER NOT NULL, "
        "robot_id TEXT NOT NULL, zone_key TEXT NOT NULL, missions INTEGER NOT NULL, "
        "PRIMARY KEY (span, bucket, robot_id, zone_key)) WITHOUT ROWID",
        "CREATE TABLE delay_rollup (span INTEGER NOT NULL, bucket INTEGER NOT NULL, "
        "robot_id TEXT NOT NULL, cause TEXT NOT NULL, events INTEGER NOT NULL, "
        "delay_s REAL NOT NULL, PRIMARY KEY (span, bucket, robot_id, cause)) WITHOUT ROWID",
        # each robot's completed missions by lateness: its p95 and max are read from here
        "CREATE INDEX missions_lateness ON missions (robot_id, COALESCE(lateness_s, 0.0), "
        "ended_unix) WHERE status = 'completed'",
    ]
    return [*tables, *triggers(d), *_backfill(d)]


TABLES = ("lateness_rollup", "cause_rollup", "zone_rollup", "delay_rollup")
TRIGGERS = (
    "rollup_mission_insert",
    "rollup_mission_update",
    "rollup_mission_delete",
    "rollup_event_insert",
    "rollup_event_delete",
)


class Executes(Protocol):
    """What the rollups' bulk-load steps use of a connection of the history: running one
    statement without parameters (service.store.db.Connection has more)."""

    def execute(self, sql: str, /) -> object: ...


TRIGGER_TABLES = ("missions", "missions", "missions", "events", "events")


def suspend(conn: Executes) -> None:
    """Drop the triggers, for a bulk load of missions and events (`refill` after it)."""
    d = dialect_of(conn)
    for name, table in zip(TRIGGERS, TRIGGER_TABLES, strict=True):
        conn.execute(d.drop_trigger(name, table))


def refill(conn: Executes) -> None:
    """Sum the rollups afresh from the missions and events, and put the triggers back."""
    d = dialect_of(conn)
    for table in TABLES:
        conn.execute(f"DELETE FROM {table}")
    for statement in _backfill(d):
        conn.execute(statement)
    suspend(conn)
    for statement in triggers(d):
        conn.execute(statement)


def triggers(d: Dialect = SQLITE) -> list[str]:
    """The triggers that keep the rollups."""
    was, now = f"OLD.status IN {ENDED_SQL}", f"NEW.status IN {ENDED_SQL}"
    return [
        *d.trigger(
            "rollup_mission_insert",
            "INSERT ON missions",
            now,
            _mission_part("NEW", "1", "true", d),
        ),
        *d.trigger(
            "rollup_mission_update",
            "UPDATE OF status, robot_id, ended_unix, lateness_s, causes_json ON missions",
            f"({was}) OR ({now})",
            [
                *_mission_part("OLD", "-1", was, d),
                *_mission_part("NEW", "1", now, d),
                *_tidy("OLD", d),
            ],
        ),
        *d.trigger(
            "rollup_mission_delete",
            "DELETE ON missions",
            was,
            [*_mission_part("OLD", "-1", "true", d), *_tidy("OLD", d)],
        ),
        *d.trigger(
            "rollup_event_insert",
            "INSERT ON events",
            f"NEW.kind = 'obstacle_cleared' AND {d.json_valid('NEW.data_json')}",
            [_event_part("NEW", "1", d)],
        ),
        *d.trigger(
            "rollup_event_delete",
            "DELETE ON events",
            f"OLD.kind = 'obstacle_cleared' AND {d.json_valid('OLD.data_json')}",
            [
                _event_part("OLD", "-1", d),
                "DELETE FROM delay_rollup WHERE events = 0 AND (span, bucket, robot_id) IN "
                f"(SELECT s.span, {_bucket('m.ended_unix', d)}, m.robot_id FROM missions m, "
                f"{_SPANS} WHERE m.id = OLD.mission_id AND {_on_span('m.ended_unix')})",
            ],
        ),
    ]


# The SQL of a stored mission's cause entries, for the reads that sum them as the triggers do.
def cause_sql(d: Dialect) -> str:
    """The cause of `value`, one entry of `causes_sql`."""
    return _cause(d)


def share_sql(d: Dialect) -> str:
    """[s] The lateness share of `value`."""
    return _share(d)


def cause_delay_sql(d: Dialect) -> str:
    """[s] The delay of `value`."""
    return _cause_delay(d)


def causes_sql(row: str, d: Dialect = SQLITE) -> str:
    """The entries of mission `row`'s causes, each as `value` (none when they are not
    valid JSON)."""
    return _causes(row, d)


def kind_sql(cause: str, d: Dialect = SQLITE) -> str:
    """The kind of a cause in SQL: its text up to the first colon, all of it without one
    (`service.store.causes.cause_kind`)."""
    at = d.instr(cause, "':'")
    return f"(CASE WHEN {at} > 0 THEN substr({cause}, 1, {at} - 1) ELSE {cause} END)"
