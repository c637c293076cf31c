"""The stored history as the API reads it: a mission's trace page by page, the alerts with
their deliveries, the lateness report."""

from __future__ import annotations

import functools
from collections.abc import AsyncIterator, Sequence
from datetime import datetime

import msgspec

from service.clock import iso_from_unix
from service.fleet import reports
from service.fleet.reads import MissionReader
from service.schemas import LatenessReport
from service.schemas.history import AlertDeliveryPublic, AlertPage, AlertPublic
from service.store import history
from service.store.records import TelemetryRecord
from service.store.writer import Store
from service.util import unix_of
from service.webhooks.config import Webhook

TRACE_PAGE_ROWS = 2000  # samples a trace reads from the store at a time


class HistoryReader:
    """Reads of the history for the API, each one writer job at a time."""

    def __init__(self, store: Store, webhooks: Sequence[Webhook], missions: MissionReader) -> None:
        """`webhooks`: the alert webhooks as configured (a delivery names its webhook by its
        number among them); `missions`: where a trace's mission is looked up (404)."""
        self._store = store
        self._webhooks = webhooks
        self._missions = missions

    async def lateness_report(
        self,
        robot_id: str | None,
        since: datetime | None,
        until: datetime | None,
        top_causes: int = reports.TOP_CAUSES,
    ) -> LatenessReport:
        return await reports.lateness_report(self._store, robot_id, since, until, top_causes)

    async def mission_trace(self, mission_id: str) -> AsyncIterator[list[TelemetryRecord]]:
        """A mission's stored samples in time order, TRACE_PAGE_ROWS at a time (the module's
        value when the read begins): a 404 at once for
        a mission that does not exist, then pages read one by one as they are consumed, so a
        trace of any length is served in bounded memory and the writer is held one short
        query at a time."""
        await self._missions.get(mission_id)  # 404 for a mission that does not exist
        store, page_rows = self._store, TRACE_PAGE_ROWS

        async def pages() -> AsyncIterator[list[TelemetryRecord]]:
            after: history.TraceKey | None = None
            while True:
                read = functools.partial(
                    history.trace_page, mission_id=mission_id, after=after, limit=page_rows
                )
                rows, after = await store.call(read)
                yield rows
                if after is None:
                    return

        return pages()

    async def alerts_page(
        self,
        since: datetime | None,
        until: datetime | None,
        kind: str | None,
        robot_id: str | None,
        mission_id: str | None,
        after_id: int | None,
        limit: int,
    ) -> AlertPage:
        where = history.AlertFilter(
            None if since is None else iso_from_unix(unix_of(since)),
            None if until is None else iso_from_unix(unix_of(until)),
            kind,
            robot_id,
            mission_id,
            after_id,
        )
        found = await self._store.call(lambda conn: history.alerts(conn, where, limit))
        numbers = {w.key: w.index for w in self._webhooks}
        return AlertPage(
            alerts=[
                AlertPublic(
                    id=s.id,
                    **msgspec.structs.asdict(s.alert),
                    deliveries=[
                        AlertDeliveryPublic(
                            id=d.id,
                            webhook=numbers.get(d.webhook),
                            host=d.host,
                            state=d.state.value,
                            attempts=d.attempts,
                            last_error=d.last_error,
                            last_attempt_at=d.last_attempt_at,
                            delivered_at=d.delivered_at,
                            given_up_reason=d.given_up_reason,
                        )
                        for d in s.deliveries
                    ],
                )
                for s in found
            ],
            next_after_id=found[-1].id if len(found) == limit else None,
        )
