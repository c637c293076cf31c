"""Imported by the workers' fork server (`service.workers.pool.PRELOAD`): the batch kernels
compiled, or loaded from numba's cache, once before any worker forks, so that no worker's
first batch waits for them."""

from __future__ import annotations

import logging

from sim.batch import warm

log = logging.getLogger(__name__)

BACKEND: str | None  # the kernels warmed, None: none ahead
try:
    BACKEND = warm()
except Exception as exc:  # a preload must not take the fork server down: warm later
    log.warning("the batch kernels were not compiled ahead: %s", exc)
    BACKEND = None
