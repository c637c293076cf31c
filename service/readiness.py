"""Readiness: whether the service can take work now (the store and the workers up), and why not."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

from service.schemas import Readiness

if TYPE_CHECKING:
    from service.lifespan import Services


def readiness(services: Services) -> Readiness:
    """The verdict of /readyz: ready only when the service is not stopping, the store's
    writer thread runs and its database answers, and every worker process is up; otherwise
    each reason in a sentence."""
    reasons: list[str] = []
    if services.stopping:
        reasons.append("The service is stopping: send new work to another instance.")
    writer = services.store
    store = writer.writer_alive
    if not store:
        reasons.append(
            "The history's writer thread is not running: nothing can be stored; the log says "
            "why, and a restart of the service brings it back."
        )
    elif writer.away_since is not None:
        store = False
        away_s = time.monotonic() - writer.away_since
        reasons.append(
            f"The history's PostgreSQL server has not answered for {away_s:.0f} s: "
            f"{writer.queued} writes wait in memory and run once it answers (they are lost "
            "if the service stops first); bring the server back or check its address."
        )
    workers = services.backend.status()
    for w in workers:
        if w.ready:
            continue
        if not w.alive:
            reasons.append(f"Worker {w.index} died and is being restarted: ask again in a moment.")
        elif w.restarts:
            reasons.append(
                f"Worker {w.index} was restarted and has not reported yet (its robots are being "
                "restored from their checkpoints): ask again in a moment."
            )
        else:
            reasons.append(f"Worker {w.index} is starting: ask again in a moment.")
    return Readiness(
        status="not_ready" if reasons else "ready",
        reasons=reasons,
        store=store,
        workers_ready=sum(w.ready for w in workers),
        workers=len(workers),
    )
