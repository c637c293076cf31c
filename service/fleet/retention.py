"""The history's thinning jobs: traces past the full-rate window decimated, and past the
detail window deleted with the events that restate other rows; a slice per writer job
(other writes run between two: the writer is never held long)."""

from __future__ import annotations

import functools

from service.store import decimate, details
from service.store.writer import Store

DECIMATE_SLICE_S = 10.0  # [s] of Unix time per writer job (at 1000 robots, 20,000 samples)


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
