"""Fan-out of stream messages: to WebSocket clients encoded once, to in-process readers as
they are; the latest per key kept."""

from __future__ import annotations

import asyncio
import itertools
from collections.abc import Callable, Iterator
from typing import Generic, TypeVar

from service.messages import StreamMessage, Topic, encode

Message = StreamMessage
Filter = Callable[[Message], bool]
Encoder = Callable[[Message], str]
Slot = tuple[str, str] | tuple[str, int]

MAX_UNKEYED = 1000  # pending one-off messages (events, alerts) per client before dropping

T = TypeVar("T")  # what a subscription queues: the JSON text, or the message itself


def encode_message(msg: Message) -> str:
    """The JSON text of one stream message (compact, one line, finite numbers only)."""
    return encode(msg)


def message_key(msg: Message) -> tuple[str, str] | None:
    """The slot a message overwrites in a slow client's queue; None: it queues on its own.

    The latest profile of a robot (its two latest poses: `Subscription.put`), the latest
    state of a mission or obstacle is all a late reader needs; events and alerts are
    one-offs (`StreamMessage.key`).
    """
    return msg.key()


class _Slots(Generic[T]):
    """One reader's pending messages: insertion-ordered slots, bounded.

    What a slot holds (a text, a message) is shared by every subscription that holds it;
    a slot costs a reader a dict entry, not a copy of the message.
    """

    def __init__(self, accept: Filter | None = None) -> None:
        self._accept = accept
        self._pending: dict[Slot, T] = {}
        self._seq = itertools.count()
        self._unkeyed = 0
        self._ready = asyncio.Event()
        self.dropped = 0  # one-off messages dropped because the client was too slow
        self.closed = False

    def accepts(self, msg: Message) -> bool:
        return not self.closed and (self._accept is None or self._accept(msg))

    def put(self, key: tuple[str, str] | None, item: T) -> None:
        """Keep `item` in slot `key` (None: a one-off), replacing what the slot held.

        A pose key has two slots, the robot's two latest poses, oldest first: a client
        served once per pose period gets every pose even when two of one robot fall
        between two of its frames (the worker's and the frames' periods drift apart).
        """
        slot: Slot
        if key is not None and key[0] == "pose" and key in self._pending:
            later = ("pose+", key[1])
            if later in self._pending:
                self._pending[key] = self._pending[later]  # the oldest of the three goes
            slot = later
        elif key is None:
            if self._unkeyed >= MAX_UNKEYED:
                oldest = next(k for k in self._pending if k[0] == "#")
                del self._pending[oldest]
                self._unkeyed -= 1
                self.dropped += 1
            slot = ("#", next(self._seq))
            self._unkeyed += 1
        else:
            slot = key
        self._pending[slot] = item
        self._ready.set()

    def __len__(self) -> int:
        return len(self._pending)

    def drain(self) -> list[T]:
        """Take every pending message, oldest slot first."""
        out = list(self._pending.values())
        self._pending.clear()
        self._unkeyed = 0
        self._ready.clear()
        return out

    async def wait(self) -> None:
        """Until something is pending or the subscription is closed."""
        await self._ready.wait()

    async def next_batch(self) -> list[T]:
        """Wait until something is pending, then take all of it, oldest first."""
        await self.wait()
        return self.drain()

    def close(self) -> None:
        self.closed = True
        self._ready.set()


class Subscription(_Slots[str]):
    """A WebSocket client's pending messages, as the JSON text that it is sent."""


class MessageSubscription(_Slots[Message]):
    """An in-process reader's pending messages (the dashboard's), the message objects
    themselves: nothing is encoded for it, nothing decoded."""


class Hub:
    """Topics of subscriptions, used from the event loop only.

    A message is encoded at most once, however many text subscriptions take it, and not at
    all when none does (a message subscription takes it as it is).
    """

    def __init__(self, encode: Encoder = encode_message) -> None:
        self._subs: dict[Topic, set[Subscription]] = {}
        self._readers: dict[Topic, set[MessageSubscription]] = {}
        self._encode = encode

    def subscribe(self, topic: Topic, accept: Filter | None = None) -> Subscription:
        sub = Subscription(accept)
        self._subs.setdefault(topic, set()).add(sub)
        return sub

    def subscribe_messages(self, topic: Topic, accept: Filter | None = None) -> MessageSubscription:
        """A subscription that gets the message objects, for a reader in this process."""
        sub = MessageSubscription(accept)
        self._readers.setdefault(topic, set()).add(sub)
        return sub

    def unsubscribe(self, topic: Topic, sub: Subscription | MessageSubscription) -> None:
        sub.close()
        if isinstance(sub, MessageSubscription):
            self._readers.get(topic, set()).discard(sub)
        else:
            self._subs.get(topic, set()).discard(sub)

    def publish(self, topic: Topic, msg: Message) -> None:
        subs = self._subs.get(topic)
        readers = self._readers.get(topic)
        if not subs and not readers:
            return
        key = message_key(msg)
        for reader in readers or ():
            if reader.accepts(msg):
                reader.put(key, msg)
        text: str | None = None
        for sub in subs or ():
            if sub.accepts(msg):
                if text is None:
                    text = self._encode(msg)
                sub.put(key, text)

    def encode(self, msg: Message) -> str:
        """The text of a message sent outside `publish` (a snapshot), with the same encoder."""
        return self._encode(msg)

    def subscribers(self, topic: Topic) -> Iterator[Subscription]:
        return iter(tuple(self._subs.get(topic, ())))

    def close(self) -> None:
        for subs in self._subs.values():
            for sub in subs:
                sub.close()
        for readers in self._readers.values():
            for reader in readers:
                reader.close()
        self._subs.clear()
        self._readers.clear()
