"""The history's retention: what is older than --history-days deleted; traces past the
full-rate window decimated, and past the detail window deleted with the events that restate
other rows; a batch or a slice per writer job (other writes run between two: the writer is
never held long)."""

from __future__ import annotations

import asyncio
import functools
import logging

from service.clock import Clock, iso_from_unix
from service.settings import Settings
from service.store import decimate, details, history
from service.store.writer import Store

log = logging.getLogger(__name__)

DECIMATE_SLICE_S = 10.0  # [s] of Unix time per writer job (at 1000 robots, 20,000 samples)
PRUNE_BATCH_ROWS = 500  # rows of each table one retention job deletes
PRUNE_PERIOD_S = 3600.0  # [s] wall between two runs of the retention job


async def decimate_history(
    store: Store, now_unix: float, full_hours: float, keep_every_s: float
) -> int:
    """Decimate the samples older than `full_hours` before `now_unix` that the last run
    left (`service.store.decimate`); the samples removed."""
    until = now_unix - full_hours * 3600.0
    start = await store.call(decimate.mark)
    removed = 0
    while start is None or start < until:
        job = functools.partial(
            decimate.decimate_slice,
            from_unix=start,
            until_unix=until,
            slice_s=DECIMATE_SLICE_S,
            keep_every_s=keep_every_s,
        )
        done = await store.call(job)
        removed += done.removed
        if done.next_unix is None:
            break
        start = done.next_unix
    return removed


async def thin_details(store: Store, now_unix: float, detail_days: float) -> tuple[int, int]:
    """Delete the trace samples older than `detail_days` before `now_unix` and the events
    of `service.store.details.RESTATED_KINDS` as old; (events, samples) deleted."""
    until = now_unix - detail_days * 86400.0
    events = samples = 0
    while True:
        step = await store.call(functools.partial(details.thin_step, until_unix=until))
        events += step.events
        samples += step.samples
        if step.done:
            return events, samples


class Retention:
    """The retention job's three passes over the history, by the settings' windows."""

    def __init__(self, clock: Clock, store: Store, settings: Settings) -> None:
        self.clock = clock
        self.store = store
        self.settings = settings

    async def prune(self, now_unix: float | None = None) -> int:
        """Delete what is older than `history_days`, a batch per writer job (other writes
        run between two batches: the writer is never held for long); the rows deleted."""
        now = self.clock.unix_now() if now_unix is None else now_unix
        before = history.retention_cutoff(now, self.settings.history_days)
        before_iso = iso_from_unix(before)
        deleted = 0
        while True:
            n = await self.store.call(
                lambda conn: history.prune(conn, before, before_iso, PRUNE_BATCH_ROWS)
            )
            deleted += n
            if n == 0:
                return deleted

    async def decimate(self, now_unix: float | None = None) -> int:
        """Thin the traces older than --history-full-hours (`decimate_history`); the samples
        removed."""
        now = self.clock.unix_now() if now_unix is None else now_unix
        s = self.settings
        return await decimate_history(self.store, now, s.history_full_hours, s.history_keep_every_s)

    async def thin(self, now_unix: float | None = None) -> tuple[int, int]:
        """Delete the traces and the restating events older than --history-detail-days
        (`thin_details`); (events, samples) deleted."""
        now = self.clock.unix_now() if now_unix is None else now_unix
        return await thin_details(self.store, now, self.settings.history_detail_days)


async def prune_periodically(retention: Retention, period_s: float = PRUNE_PERIOD_S) -> None:
    """The retention job: at start, then every `period_s`."""
    s = retention.settings
    while True:
        try:
            deleted = await retention.prune()
            if deleted:
                log.info("Retention: %d history rows older than %g days deleted.", deleted,
                         s.history_days)  # fmt: skip
            events, samples = await retention.thin()
            if events or samples:
                log.info("Retention: %d events and %d trace samples older than %g days "
                         "deleted.", events, samples, s.history_detail_days)  # fmt: skip
            thinned = await retention.decimate()
            if thinned:
                log.info("Retention: %d trace samples older than %g hours decimated.", thinned,
                         s.history_full_hours)  # fmt: skip
        except Exception:
            log.exception("The retention job failed; it runs again in %g s.", period_s)
        await asyncio.sleep(period_s)
