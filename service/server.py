"""uvicorn's server for `ontime serve`: stop signals reach the app at once; a clean stop exits 0."""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Callable, Iterator
from types import FrameType

import uvicorn

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
# what `signal.signal` takes and gives back: a function, SIG_DFL or SIG_IGN, or None (a
# handler not installed from Python)
SignalHandler = Callable[[int, FrameType | None], object] | int | signal.Handlers | None


class Server(uvicorn.Server):
    """Calls `on_stop_signal` from the signal handler, before uvicorn starts its graceful
    stop: the lifespan's shutdown comes only after the open connections have closed (up to
    `timeout_graceful_shutdown`), and until then the app must already know it is stopping.
    """

    def __init__(self, config: uvicorn.Config, on_stop_signal: Callable[[], None]) -> None:
        super().__init__(config)
        self._on_stop_signal = on_stop_signal

    def handle_exit(self, sig: int, frame: FrameType | None) -> None:
        self._on_stop_signal()
        super().handle_exit(sig, frame)


def _absorb(sig: int, frame: FrameType | None) -> None:
    """The stop this signal asked for is done: nothing is left to do."""


@contextlib.contextmanager
def stop_signals_end_cleanly() -> Iterator[None]:
    """Run uvicorn inside this so that a stop by SIGINT or SIGTERM exits with status 0.

    After its graceful stop uvicorn restores the handlers it found and raises the signal
    again, so that the process ends as the signal's default would have it (status -15, or a
    KeyboardInterrupt traceback for SIGINT). The stop is already complete by then: the
    handlers it finds here take the repeat and do nothing, and the originals come back after.
    """
    previous: dict[int, SignalHandler] = {sig: signal.signal(sig, _absorb) for sig in STOP_SIGNALS}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
