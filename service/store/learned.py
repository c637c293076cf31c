"""What the obstacle model has learned, kept in the history: its sums per zone, so that a
start reads them instead of learning every completed mission again.

The state is the model's sufficient statistics (`service.fleet.zonehistory`): per zone the
exposure [m] and the obstacles met, and every blocking time seen whole or only known longer
[s] (recorded a row each, packed into one blob per zone at the next start: `compact`); the
rates' level and each zone's posterior are fitted from them at start, as from a
history learned whole. The exposure is an exact sum (Shewchuk's partials, `add_exact`) and
the blocking times a multiset (kept sorted), so the model is a function of the set of
missions learned, whatever the order: a start on the state gives the very model, to the
last bit, that learning every one of those missions at once gives.

A mission counts once: its lesson is added in the same writer job that marks its row
(`missions.model_learned`), and a mission already marked is skipped; the completed missions
a start finds unmarked (a process that stopped between the completion and the lesson's job,
or a history from before this table) are learned then and recorded.

Retention does not unlearn: a mission deleted past --history-days stays in the sums, as it
stays in the model of the running service that learned it (the state is what was learned,
not a view of the rows kept). The state belongs to one zone grid and one set of learning
rules (its `key`); a start with another map or other rules learns the history kept again.
"""

from __future__ import annotations

import bisect
import logging
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from service.store.db import Connection, dumps, loads
from service.store.history import OBSTACLE_EVENT_KINDS, event_of_row, route_of_row
from service.store.records import CompletedRoute, EventRecord

Conn = Connection
log = logging.getLogger(__name__)
PACKED = np.dtype("<f8")  # a pack's blocking times [s]: little-endian doubles, ascending


def add_exact(partials: list[float], x: float) -> None:
    """Add `x` to the exact sum that `partials` hold (non-overlapping floats, Shewchuk's
    algorithm as `math.fsum` runs it): `math.fsum(partials)` is then the correctly rounded
    sum of every number added, in whatever order they came."""
    i = 0
    for y in partials:
        if abs(x) < abs(y):
            x, y = y, x
        hi = x + y
        lo = y - (hi - x)
        if lo:
            partials[i] = lo
            i += 1
        x = hi
    partials[i:] = [x]


@dataclass(frozen=True, slots=True)
class Lesson:
    """What one completed mission taught the obstacle model, zone by zone."""

    mission_id: str | None  # its row, marked learned with it (None: no row to mark)
    metres: tuple[tuple[str, float], ...] = ()  # (zone, [m] exposure)
    obstacles: tuple[tuple[str, int], ...] = ()  # (zone, obstacles met)
    blockings: tuple[tuple[str, float], ...] = ()  # (zone, [s] a blocking time seen whole)
    longer: tuple[tuple[str, float], ...] = ()  # (zone, [s] one only known to be longer)


@dataclass(slots=True)
class ZoneSums:
    """The sums of every lesson learned: what the model is fitted to."""

    metres: dict[str, list[float]] = field(default_factory=dict)
    """[m] exposure per zone, as the partials of its exact sum (`add_exact`)."""
    obstacles: dict[str, int] = field(default_factory=dict)
    blockings: dict[str, list[float]] = field(default_factory=dict)  # [s] ascending
    longer: dict[str, list[float]] = field(default_factory=dict)  # [s] ascending
    missions: int = 0  # lessons learned

    def take(self, lesson: Lesson) -> None:
        """Count one lesson in."""
        self._take_counts(lesson)
        for zone, s in lesson.blockings:
            bisect.insort(self.blockings.setdefault(zone, []), s)
        for zone, s in lesson.longer:
            bisect.insort(self.longer.setdefault(zone, []), s)
        self.missions += 1

    def _take_counts(self, lesson: Lesson) -> None:
        for zone, metres in lesson.metres:
            add_exact(self.metres.setdefault(zone, []), metres)
        for zone, n in lesson.obstacles:
            self.obstacles[zone] = self.obstacles.get(zone, 0) + n

    def exposure(self) -> dict[str, float]:
        """[m] per zone, by zone id: the exact sums, rounded once."""
        return {z: math.fsum(self.metres[z]) for z in sorted(self.metres)}


def load(conn: Conn, key: str) -> ZoneSums | None:
    """The stored sums if they were learned under `key` (None: none, under another, or a
    row that cannot be read: the history is then learned again)."""
    row = conn.execute("SELECT key, missions FROM model_state WHERE id = 1").fetchone()
    if row is None or row["key"] != key:
        return None
    try:
        sums = _read(conn, int(row["missions"]))
    except (ValueError, TypeError) as exc:
        log.warning("The obstacle model's stored sums cannot be read (%s): learned again.", exc)
        return None
    numbers = [
        v for d in (sums.metres, sums.blockings, sums.longer) for vs in d.values() for v in vs
    ]
    if not all(math.isfinite(v) for v in numbers):
        log.warning("The obstacle model's stored sums are not all finite: learned again.")
        return None
    return sums


def _read(conn: Conn, missions: int) -> ZoneSums:
    sums = ZoneSums(missions=missions)
    for zone, metres_json, n in conn.execute(
        "SELECT zone, metres_json, obstacles FROM model_zones"
    ).fetchall():
        partials = [float(v) for v in loads(metres_json)]
        if partials:
            sums.metres[zone] = partials
        if n:
            sums.obstacles[zone] = int(n)
    for zone, whole, packed in conn.execute(
        "SELECT zone, whole, times FROM model_blocking_packs"
    ).fetchall():
        (sums.blockings if whole else sums.longer)[zone] = _unpack(packed)
    loose = conn.execute("SELECT zone, whole, blocked_s FROM model_blockings").fetchall()
    for zone, whole, s in loose:
        (sums.blockings if whole else sums.longer).setdefault(zone, []).append(float(s))
    if loose:
        for times in (*sums.blockings.values(), *sums.longer.values()):
            times.sort()
    return sums


def _unpack(packed: bytes) -> list[float]:
    times: list[float] = np.frombuffer(packed, dtype=PACKED).tolist()
    return times


def compact(conn: Conn) -> int:
    """Move the blocking times recorded one by one into each zone's pack (ascending, in
    one blob: a start reads a few blobs, not a row per time); the times moved."""
    loose: dict[tuple[str, int], list[float]] = {}
    for zone, whole, s in conn.execute(
        "SELECT zone, whole, blocked_s FROM model_blockings"
    ).fetchall():
        loose.setdefault((zone, int(whole)), []).append(float(s))
    for (zone, whole), times in loose.items():
        row = conn.execute(
            "SELECT times FROM model_blocking_packs WHERE zone = ? AND whole = ?", (zone, whole)
        ).fetchone()
        merged = sorted((_unpack(row[0]) if row is not None else []) + times)
        conn.execute(
            "INSERT INTO model_blocking_packs (zone, whole, times) VALUES (?, ?, ?) "
            "ON CONFLICT (zone, whole) DO UPDATE SET times = excluded.times",
            (zone, whole, np.asarray(merged, dtype=PACKED).tobytes()),
        )
    conn.execute("DELETE FROM model_blockings")
    return sum(len(t) for t in loose.values())


def reset(conn: Conn, key: str) -> None:
    """Forget the stored sums and every mission's mark: the state starts empty under
    `key`, to be learned again from the history kept."""
    conn.execute("DELETE FROM model_zones")
    conn.execute("DELETE FROM model_blockings")
    conn.execute("DELETE FROM model_blocking_packs")
    conn.execute("UPDATE missions SET model_learned = NULL WHERE model_learned IS NOT NULL")
    conn.execute(
        "INSERT INTO model_state (id, key, missions) VALUES (1, ?, 0) "
        "ON CONFLICT (id) DO UPDATE SET key = excluded.key, missions = 0",
        (key,),
    )


def record(conn: Conn, lessons: Sequence[Lesson], unreadable: Sequence[str] = ()) -> int:
    """Add `lessons` to the stored sums and mark their missions, in one job; a lesson of a
    mission already marked is left out (it is in the sums). The missions `unreadable`
    (`Unlearned`) are marked with nothing learned. The lessons added."""
    for mission_id in unreadable:
        _mark(conn, mission_id)
    fresh: list[Lesson] = []
    for lesson in lessons:
        if lesson.mission_id is not None and not _mark(conn, lesson.mission_id):
            continue
        fresh.append(lesson)
    if not fresh:
        return 0
    touched = sorted(
        {z for lesson in fresh for z, _ in lesson.metres}
        | {z for lesson in fresh for z, _ in lesson.obstacles}
    )
    sums = _zones(conn, touched)
    for lesson in fresh:
        sums._take_counts(lesson)
    conn.executemany(
        "INSERT INTO model_zones (zone, metres_json, obstacles) VALUES (?, ?, ?) "
        "ON CONFLICT (zone) DO UPDATE SET metres_json = excluded.metres_json, "
        "obstacles = excluded.obstacles",
        [(z, dumps(sums.metres.get(z, [])), sums.obstacles.get(z, 0)) for z in touched],
    )
    conn.executemany(
        "INSERT INTO model_blockings (zone, whole, blocked_s) VALUES (?, ?, ?)",
        [(z, 1, s) for lesson in fresh for z, s in lesson.blockings]
        + [(z, 0, s) for lesson in fresh for z, s in lesson.longer],
    )
    conn.execute("UPDATE model_state SET missions = missions + ? WHERE id = 1", (len(fresh),))
    return len(fresh)


def _mark(conn: Conn, mission_id: str) -> bool:
    """Mark the mission learned; False if it was already (a mission without a row, deleted
    meanwhile, is learned all the same: nothing could count it again)."""
    changed = conn.execute(
        "UPDATE missions SET model_learned = 1 WHERE id = ? AND model_learned IS NULL",
        (mission_id,),
    ).rowcount
    if changed:
        return True
    return conn.execute("SELECT 1 FROM missions WHERE id = ?", (mission_id,)).fetchone() is None


def _zones(conn: Conn, zones: Iterable[str]) -> ZoneSums:
    """The stored sums of `zones` (exposure and obstacles)."""
    out = ZoneSums()
    for zone in zones:
        row = conn.execute(
            "SELECT metres_json, obstacles FROM model_zones WHERE zone = ?", (zone,)
        ).fetchone()
        if row is not None:
            out.metres[zone] = [float(v) for v in loads(row["metres_json"])]
            out.obstacles[zone] = int(row["obstacles"])
    return out


@dataclass(frozen=True, slots=True)
class Unlearned:
    """A page of the completed missions not learned yet."""

    routes: list[CompletedRoute]  # in the order they were submitted
    unreadable: list[str]  # mission ids whose route cannot be read: nothing to learn
    last_seq: int | None  # the page's last mission (None: there are no more)


def unlearned(conn: Conn, after_seq: int = 0, limit: int = 5000) -> Unlearned:
    """Up to `limit` completed missions past `after_seq` not marked learned, with their
    obstacle events in the order they happened (the missions' `seq` order)."""
    rows = conn.execute(
        # by the index of the missions not learned: at a start after the first, it is empty
        "SELECT seq, id, start_json, waypoints_json FROM missions INDEXED BY missions_unlearned "
        "WHERE status = 'completed' AND model_learned IS NULL AND seq > ? ORDER BY seq LIMIT ?",
        (after_seq, limit),
    ).fetchall()
    if not rows:
        return Unlearned([], [], None)
    last = int(rows[-1]["seq"])
    kinds = ", ".join("?" * len(OBSTACLE_EVENT_KINDS))
    events: dict[str, list[EventRecord]] = {}
    for r in conn.execute(
        "SELECT e.mission_id, e.robot_id, e.t_s, e.time, e.kind, e.data_json "
        "FROM missions m INDEXED BY missions_unlearned JOIN events e ON e.mission_id = m.id "
        "WHERE m.status = 'completed' AND m.model_learned IS NULL AND m.seq > ? "
        f"AND m.seq <= ? AND e.kind IN ({kinds}) ORDER BY e.id",
        (after_seq, last, *OBSTACLE_EVENT_KINDS),
    ).fetchall():
        events.setdefault(r["mission_id"], []).append(event_of_row(r))
    routes, unreadable = [], []
    for r in rows:
        points = route_of_row(r)
        if points is None:
            unreadable.append(r["id"])
        else:
            routes.append(CompletedRoute(points, tuple(events.get(r["id"], ())), r["id"]))
    return Unlearned(routes, unreadable, last)
