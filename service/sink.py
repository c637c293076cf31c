"""What the service needs of its dashboard: a sink of stream messages that it starts, feeds
and stops, and the refusal its operator actions raise.

The dashboard itself is not part of service/: whoever builds the app (the CLI) passes its
factory in (`create_app(..., dashboard_factory=...)`), so that service/ never imports it.
"""

from __future__ import annotations

from typing import Protocol

from service.messages import StreamMessage


class ActionRefused(Exception):
    """An action the service refused (no access, no such obstacle...); the message says why."""


class StreamSink(Protocol):
    """A reader of every telemetry and alert message, in this process (the dashboard)."""

    @property
    def port(self) -> int:
        """The port it serves browsers on, on loopback (known once started)."""
        ...

    def start(self) -> None: ...

    def stop(self) -> None: ...

    def publish(self, msg: StreamMessage) -> None:
        """Take one message as the hub holds it; thread-safe, never blocks for long."""
        ...
