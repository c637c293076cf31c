"""The service's one MQTT connection: subscribe to the vehicles' topics, publish ontime's.

It reconnects with a back-off doubling from MIN_BACKOFF_S to MAX_BACKOFF_S; what is
published while the broker is away waits (up to MAX_PENDING messages, the oldest dropped
first) and goes out once it is back.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from urllib.parse import urlsplit

import aiomqtt

from service.vda5050.messages import INBOUND_TOPICS

log = logging.getLogger(__name__)

MIN_BACKOFF_S = 0.1  # [s] wall, the first wait before a reconnect
MAX_BACKOFF_S = 10.0  # [s] wall, the longest
KEEPALIVE_S = 10  # [s] MQTT keep-alive
MAX_PENDING = 10_000  # messages kept for the broker while it is away
DEFAULT_PORT = 1883


@dataclass(frozen=True, slots=True)
class BrokerAddress:
    host: str
    port: int

    @classmethod
    def parse(cls, url: str) -> BrokerAddress:
        """`mqtt://host[:port]`; ValueError says what is wrong."""
        parts = urlsplit(url)
        if parts.scheme not in ("mqtt", "tcp"):
            raise ValueError(f"--mqtt-url {url!r} must start with mqtt://, as in mqtt://host:1883")
        if not parts.hostname or parts.path not in ("", "/") or parts.query or parts.username:
            raise ValueError(
                f"--mqtt-url {url!r} must name a host and an optional port only, as in "
                "mqtt://127.0.0.1:1883"
            )
        try:
            port = parts.port or DEFAULT_PORT
        except ValueError:
            raise ValueError(f"--mqtt-url {url!r} has a port that is not 0 to 65535") from None
        return cls(parts.hostname, port)


class MqttLink:
    """Subscribes to every vehicle's state, visualization, connection and factsheet of
    `interface`, hands each message to `on_message` (topic, payload) and publishes."""

    def __init__(
        self,
        broker: BrokerAddress,
        interface: str,
        on_message: Callable[[str, bytes], None],
        identifier: str,
    ) -> None:
        self.broker = broker
        self.interface = interface
        self._on_message = on_message
        self.identifier = identifier
        self.connected = False
        self.connects = 0  # sessions opened so far
        self._pending: deque[tuple[str, bytes, int, bool]] = deque(maxlen=MAX_PENDING)
        self._wake = asyncio.Event()

    def publish(self, topic: str, payload: bytes, qos: int = 0, retain: bool = False) -> None:
        """Send `payload` on `topic` as soon as the broker takes it; returns at once."""
        self._pending.append((topic, payload, qos, retain))
        self._wake.set()

    async def run(self) -> None:
        """Connect, and reconnect whenever the connection is lost, until cancelled."""
        backoff = MIN_BACKOFF_S
        while True:
            try:
                async with aiomqtt.Client(
                    self.broker.host,
                    self.broker.port,
                    identifier=self.identifier,
                    keepalive=KEEPALIVE_S,
                ) as client:
                    self.connected = True
                    self.connects += 1
                    backoff = MIN_BACKOFF_S
                    log.info("MQTT: connected to %s:%d", self.broker.host, self.broker.port)
                    for topic in INBOUND_TOPICS:  # every version: a wrong one is counted
                        await client.subscribe(f"{self.interface}/+/+/+/{topic}", qos=1)
                    sender = asyncio.create_task(self._send(client), name="ontime-mqtt-send")
                    try:
                        async for message in client.messages:
                            self._deliver(str(message.topic), message.payload)
                    finally:
                        sender.cancel()
                        with contextlib.suppress(asyncio.CancelledError, aiomqtt.MqttError):
                            await sender
            except aiomqtt.MqttError as exc:
                log.warning(
                    "MQTT: no connection to %s:%d (%s); trying again in %.1f s",
                    self.broker.host,
                    self.broker.port,
                    exc,
                    backoff,
                )
            finally:
                self.connected = False
            await asyncio.sleep(backoff)
            backoff = min(2 * backoff, MAX_BACKOFF_S)

    def _deliver(self, topic: str, payload: object) -> None:
        data = payload if isinstance(payload, bytes | bytearray) else str(payload).encode()
        try:
            self._on_message(topic, bytes(data))
        except Exception:  # a bug in one message's handling must not end the connection
            log.exception("MQTT: handling a message on %s failed", topic[:200])

    async def _send(self, client: aiomqtt.Client) -> None:
        while True:
            while self._pending:
                topic, payload, qos, retain = self._pending[0]
                await client.publish(topic, payload, qos=qos, retain=retain)
                self._pending.popleft()  # only once the broker took it
            self._wake.clear()
            await self._wake.wait()
