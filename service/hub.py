"""Fan-out of stream messages to WebSocket clients; a slow client gets the latest per key."""

from __future__ import annotations

import asyncio
import itertools
from collections.abc import Callable, Iterator

from service.messages import StreamMessage, Topic

Message = StreamMessage
Filter = Callable[[Message], bool]
Slot = tuple[str, str] | tuple[str, int]

MAX_UNKEYED = 1000  # pending one-off messages (events, alerts) per client before dropping


def message_key(msg: Message) -> tuple[str, str] | None:
    """The slot a message overwrites in a slow client's queue; None: it queues on its own.

    The latest pose or profile of a robot, the latest state of a mission or obstacle is
    all a late reader needs; events and alerts are one-offs (`StreamMessage.key`).
    """
    return msg.key()


class Subscription:
    """One client's pending messages: an insertion-ordered dict of slots, bounded."""

    def __init__(self, accept: Filter | None = None) -> None:
        self._accept = accept
        self._pending: dict[Slot, Message] = {}
        self._seq = itertools.count()
        self._unkeyed = 0
        self._ready = asyncio.Event()
        self.dropped = 0  # one-off messages dropped because the client was too slow
        self.closed = False

    def offer(self, msg: Message) -> None:
        if self.closed or (self._accept is not None and not self._accept(msg)):
            return
        key: Slot | None = message_key(msg)
        if key is None:
            if self._unkeyed >= MAX_UNKEYED:
                oldest = next(k for k in self._pending if k[0] == "#")
                del self._pending[oldest]
                self._unkeyed -= 1
                self.dropped += 1
            key = ("#", next(self._seq))
            self._unkeyed += 1
        self._pending[key] = msg
        self._ready.set()

    def __len__(self) -> int:
        return len(self._pending)

    def drain(self) -> list[Message]:
        out = list(self._pending.values())
        self._pending.clear()
        self._unkeyed = 0
        self._ready.clear()
        return out

    async def next_batch(self) -> list[Message]:
        """Wait until something is pending, then take all of it, oldest first."""
        await self._ready.wait()
        return self.drain()

    def close(self) -> None:
        self.closed = True
        self._ready.set()


class Hub:
    """Topics of subscriptions, used from the event loop only."""

    def __init__(self) -> None:
        self._subs: dict[Topic, set[Subscription]] = {}

    def subscribe(self, topic: Topic, accept: Filter | None = None) -> Subscription:
        sub = Subscription(accept)
        self._subs.setdefault(topic, set()).add(sub)
        return sub

    def unsubscribe(self, topic: Topic, sub: Subscription) -> None:
        sub.close()
        self._subs.get(topic, set()).discard(sub)

    def publish(self, topic: Topic, msg: Message) -> None:
        for sub in self._subs.get(topic, ()):
            sub.offer(msg)

    def subscribers(self, topic: Topic) -> Iterator[Subscription]:
        return iter(tuple(self._subs.get(topic, ())))

    def close(self) -> None:
        for subs in self._subs.values():
            for sub in subs:
                sub.close()
        self._subs.clear()
