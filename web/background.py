"""A report of the service's history read for the dashboard in a thread of its own: at
most once per period and never two at once, so that the render thread never waits on the
database; the latest report, and a version that grows each time it changes."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Generic, TypeVar

T = TypeVar("T")


class BackgroundRead(Generic[T]):
    """`maybe(fetch)` starts a read by `fetch` in a thread when `period_s` has passed since
    the last one began (and none is running); `latest()` is what the last read gave."""

    def __init__(self, period_s: float, name: str, failure: str, log: logging.Logger) -> None:
        self.period_s = period_s
        self._name = name  # of the reading thread
        self._failure = failure  # logged, with the exception, when a read fails
        self._log = log
        self._lock = threading.Lock()
        self._report: T | None = None
        self._version = 0
        self._next = 0.0  # [s] monotonic: the next read begins no sooner
        self.busy = threading.Event()  # set while a read runs

    def again(self) -> None:
        """The next `maybe` reads at once, whenever the last read began."""
        self._next = 0.0

    def latest(self) -> tuple[T | None, int]:
        """The last report read (None: none yet) and its version (0: none yet)."""
        with self._lock:
            return self._report, self._version

    def maybe(self, fetch: Callable[[], T]) -> None:
        mono = time.monotonic()
        if mono < self._next or self.busy.is_set():
            return
        self._next = mono + self.period_s
        self.busy.set()

        def read() -> None:
            try:
                report = fetch()
                with self._lock:
                    if report != self._report:  # the same again: nothing new to draw
                        self._report = report
                        self._version += 1
            except Exception:
                self._log.exception(self._failure)
            finally:
                self.busy.clear()

        threading.Thread(target=read, name=self._name, daemon=True).start()
