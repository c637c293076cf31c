"""The senders: each webhook's outbox delivered off the event loop's critical path.

Every alert is kept with a pending delivery to each webhook (service.store.deliveries), so
the outbox is the history itself: a restart resumes what was not delivered. A sender keeps
each robot's next pending delivery (read once for all robots at start, then one index
lookup per robot whose next one may have changed: an alert raised for it, an attempt
ended) and POSTs it, several robots at once: a robot's next alert is never sent before
its previous one is delivered or given up, and robots do not wait for each other. An
attempt is bounded in time (a receiver that takes the connection and never answers fails
it), a failed one is retried with a doubling, jittered back-off, and a delivery still
pending once its alert is older than the history's retention is given up. All of it is
awaited on the event loop (sockets, and the store's writer thread), never blocking it.
Two reads of the outbox grow with its backlog: every robot's next delivery, at start (and
every FULL_READ_EVERY_S, or when news of alerts was lost), and the count of what is
pending, with the retention's give-ups, every TIDY_EVERY_S.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import random
from collections.abc import Iterable
from dataclasses import dataclass
from datetime import datetime
from functools import partial

import httpx
import msgspec

from service.clock import Clock, iso_from_unix
from service.hub import Hub, Subscription
from service.jsontypes import JSONObject
from service.metrics import DELIVERY_RESULTS, Metrics
from service.schemas.history import AlertPublic
from service.store import deliveries
from service.store.deliveries import Attempt
from service.store.history import retention_cutoff
from service.store.records import DeliveryRecord, DueDelivery, StoredAlert
from service.store.writer import Store
from service.util import unix_of
from service.version import package_version
from service.webhooks.config import DeliveryPolicy, Webhook, sends_in_clear
from service.webhooks.signing import delivery_body, delivery_headers, sent_second
from service.webhooks.state import DeliveryState

log = logging.getLogger(__name__)

MAX_IN_FLIGHT = 8  # attempts under way per webhook: robots served side by side
TURN_EVERY_S = 0.05  # [s] wall: the least time between two turns (a burst is one turn)
TIDY_EVERY_S = 5.0  # [s] wall: the retention's give-ups and the count of what is pending
FULL_READ_EVERY_S = 600.0  # [s] wall: every robot's next delivery read again, to be sure
MAX_ANSWER_BYTES = 64 * 1024  # of an answer's body read (to keep its connection), no more
ANSWER_SHOWN_CHARS = 200  # of a refusal's body kept in the delivery's last error
STOP_GRACE_S = 2.0  # [s] wall: attempts under way at a stop may end within this
RETRY_AFTER_ERROR_S = 5.0  # [s] wall: after a turn whose read of the outbox failed
BUSY_STATUSES = frozenset({408, 429})  # with 5xx: the receiver is there but cannot take it


def backoff_s(failures: int, policy: DeliveryPolicy, jitter: float) -> float:
    """[s] The wait before the next attempt after `failures` (1 or more) failed ones:
    `retry_initial_s` doubled after each further failure, at most `retry_max_s`, and of
    that a random half to all (`jitter` in [0, 1)), so the robots' retries spread out."""
    doubled = policy.retry_initial_s * 2.0 ** min(max(failures, 1) - 1, 64)
    return min(policy.retry_max_s, doubled) * (0.5 + 0.5 * jitter)


def alert_json(stored: StoredAlert) -> JSONObject:
    """The alert as GET /alerts shows it, without its deliveries (the body's `alert`)."""
    public = AlertPublic(id=stored.id, **msgspec.structs.asdict(stored.alert))
    return public.model_dump(mode="json", exclude={"deliveries"})


@dataclass(frozen=True, slots=True)
class _Retry:
    delivery_id: str  # the robot's next delivery, which failed
    at: float  # [s] loop time of its next attempt
    unreachable: bool  # the receiver did not answer, or answered 408, 429 or 5xx


class WebhookSender:
    """Delivers one webhook's outbox, each robot's alerts in order.

    One task takes turns: it reads what may have changed, then starts the attempts that
    are due. Its state is each robot's next delivery as last read, known pending and not
    under way (`_next`), the robots whose next delivery is to be read (`_unread`), the
    attempts under way (one per robot at most, a robot never in `_next` and under way at
    once) and the robots' retry times. Only a turn starts attempts, after its reads: a
    read can overlap the end of an attempt, never its start, so what a read shows of a
    robot under way when it began is dropped (it may predate the attempt's answer), and
    the attempt's end has that robot read again."""

    def __init__(
        self,
        hook: Webhook,
        policy: DeliveryPolicy,
        store: Store,
        clock: Clock,
        metrics: Metrics,
        history_days: float,
        rng: random.Random | None = None,
    ) -> None:
        self.hook = hook
        self.policy = policy
        self._store = store
        self._clock = clock
        self._history_days = history_days
        self._rng = rng if rng is not None else random.Random()
        label = (str(hook.index), hook.host)
        self._counts = {r: metrics.alert_deliveries.labels(*label, r) for r in DELIVERY_RESULTS}
        self._pending = metrics.alert_deliveries_pending.labels(*label)
        self._latency = metrics.alert_delivery_latency.labels(*label)
        # httpx's own timeouts bound each step (connecting, each read); the attempt's
        # deadline (asyncio.timeout) bounds them together, against a receiver that
        # answers a byte at a time. Redirects are not followed: a signed alert goes
        # where it was configured to go, or fails.
        self._client = httpx.AsyncClient(
            timeout=httpx.Timeout(policy.timeout_s),
            limits=httpx.Limits(
                max_connections=MAX_IN_FLIGHT, max_keepalive_connections=MAX_IN_FLIGHT
            ),
            follow_redirects=False,
            headers={"User-Agent": f"ontime/{package_version()}"},
        )
        self._wake = asyncio.Event()
        self._next: dict[str, DueDelivery] = {}  # robot id -> its next pending delivery
        self._unread: set[str] = set()  # robots whose next delivery is to be read
        self._read_all = True  # every robot's next delivery is to be read (at start)
        self._attempts: dict[str, asyncio.Task[None]] = {}  # robot id -> its attempt
        self._sending: dict[str, DueDelivery] = {}  # robot id -> what that attempt sends
        self._retries: dict[str, _Retry] = {}  # robot id -> when its next one goes again
        self._task: asyncio.Task[None] | None = None
        self._last_full = 0.0  # [s] loop time of the last read of every robot
        self._last_tidy = -math.inf  # [s] loop time of the last tidy
        self._failing = 0  # failed attempts in a row, for the logs

    def start(self) -> None:
        self._task = asyncio.create_task(self._run(), name=f"ontime-webhook-{self.hook.index}")

    def raised(self, robot_ids: Iterable[str]) -> None:
        """Alerts were raised for these robots (they are in the store by now): each one's
        next delivery is read at the next turn, but for a robot under way (the end of its
        attempt has it read)."""
        self._unread.update(r for r in robot_ids if r not in self._attempts)
        self._wake.set()

    def read_all(self) -> None:
        """Read every robot's next delivery at the next turn (news of alerts was lost)."""
        self._read_all = True
        self._wake.set()

    async def stop(self) -> None:
        """Start no attempt more; let those under way end within STOP_GRACE_S (their
        answer is recorded), cancel the rest: they stay pending and go again after a
        restart, with the same delivery id."""
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        running = list(self._attempts.values())
        if running:
            _, late = await asyncio.wait(running, timeout=STOP_GRACE_S)
            for task in late:
                task.cancel()
            await asyncio.gather(*late, return_exceptions=True)
        await self._client.aclose()

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            began = loop.time()
            self._wake.clear()
            try:
                await self._read(began)
            except RuntimeError:  # the store is closed: the service is stopping
                return
            except Exception:
                log.exception("Alert webhook %d: the outbox could not be read.", self.hook.index)
                wait_s = RETRY_AFTER_ERROR_S
            else:
                wait_s = self._start_due(loop.time())
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(wait_s):
                    await self._wake.wait()
            await asyncio.sleep(max(0.0, began + TURN_EVERY_S - loop.time()))

    async def _read(self, now: float) -> None:
        """Bring `_next` up to date: tidy every TIDY_EVERY_S, then read every robot (at
        start, after lost news, every FULL_READ_EVERY_S) or the robots to be read."""
        if now - self._last_tidy >= TIDY_EVERY_S:
            self._last_tidy = now
            await self._tidy()
        everyone = self._read_all or now - self._last_full >= FULL_READ_EVERY_S
        if not everyone and not self._unread:
            return
        # Taken before the read is queued: a robot marked while it runs (an alert raised,
        # an attempt ended) stays marked for the next turn.
        asked, self._unread = self._unread, set()
        self._read_all = False
        busy = set(self._attempts)
        try:
            if everyone:
                self._last_full = now
                every = await self._store.call(partial(deliveries.heads, webhook=self.hook.key))
                found = {head.delivery.robot_id: head for head in every}
                asked |= self._next.keys()  # one no longer found has nothing pending
            else:
                asked -= busy
                found = await self._store.call(
                    partial(deliveries.next_of, webhook=self.hook.key, robots=sorted(asked))
                )
        except BaseException:
            self._unread |= asked
            self._read_all = self._read_all or everyone
            raise
        for robot_id in (asked | found.keys()) - busy:
            head = found.get(robot_id)
            if head is None:
                self._forget(robot_id)
                continue
            self._next[robot_id] = head
            retry = self._retries.get(robot_id)
            if retry is not None and retry.delivery_id != head.delivery.id:
                del self._retries[robot_id]  # that one ended: its back-off is no more

    def _forget(self, robot_id: str) -> None:
        self._next.pop(robot_id, None)
        self._retries.pop(robot_id, None)

    async def _tidy(self) -> None:
        """Give up what is past the retention (but the attempts under way: their answer
        decides), have the robots of those given up read again, and count what is
        pending (the gauge is as of the last tidy)."""
        now = self._clock.unix_now()
        busy = [head.delivery.id for head in self._sending.values()]
        done = await self._store.call(
            partial(
                deliveries.tidy,
                webhook=self.hook.key,
                before_iso=iso_from_unix(retention_cutoff(now, self._history_days)),
                busy=busy,
            )
        )
        self._pending.set(done.pending)
        if not done.given_up:
            return
        self._counts["given_up"].inc(done.given_up)
        log.warning(
            "Alert webhook %d (%s): %d deliveries given up, not delivered within the "
            "history's retention (%g days).",
            self.hook.index,
            self.hook.host,
            done.given_up,
            self._history_days,
        )
        for robot_id in done.robots:
            if robot_id not in self._attempts:  # else the attempt's end has it read
                self._forget(robot_id)
                self._unread.add(robot_id)

    def _start_due(self, now: float) -> float:
        """Start the attempts that are due, the oldest alert first; the wait until the next
        retry (or until the next tidy, when none comes sooner)."""
        wait_s = max(0.0, self._last_tidy + TIDY_EVERY_S - now)
        for robot_id, head in sorted(self._next.items(), key=lambda item: item[1].alert.id):
            retry = self._retries.get(robot_id)
            if retry is not None and retry.at > now:
                wait_s = min(wait_s, retry.at - now)
                continue
            if len(self._attempts) >= MAX_IN_FLIGHT:
                break  # the end of an attempt wakes the sender
            # Out of `_next` while under way: only a read after the attempt's end puts the
            # robot back, so a delivery is never started twice on one reading.
            del self._next[robot_id]
            self._sending[robot_id] = head
            self._attempts[robot_id] = asyncio.create_task(
                self._attempt(head), name=f"ontime-webhook-{self.hook.index}-attempt"
            )
        return wait_s

    async def _attempt(self, head: DueDelivery) -> None:
        d = head.delivery
        number = d.attempts + 1
        try:
            sent = sent_second(self._clock.unix_now())
            body = delivery_body(d.id, number, sent, alert_json(head.alert))
            headers = delivery_headers(self.hook.secret, body, d.id, number, sent)
            error, unreachable = await self._post(body, headers)
            done = self._clock.unix_now()
            raised = unix_of(datetime.fromisoformat(head.alert.alert.time))
            expired = raised < retention_cutoff(done, self._history_days)
            state = await self._store.call(
                partial(
                    deliveries.record_attempt,
                    attempt=Attempt(d.id, iso_from_unix(done), error, expired),
                )
            )
            self._after(d, number, error, unreachable, state, done - raised)
        except Exception:
            log.exception("Alert webhook %d: an attempt failed unexpectedly.", self.hook.index)
            wait_s = backoff_s(number, self.policy, self._rng.random())  # not at once, again
            at = asyncio.get_running_loop().time() + wait_s
            self._retries[d.robot_id] = _Retry(d.id, at, False)
        finally:
            # Its row has changed (or may have): the robot's next delivery is read again.
            self._attempts.pop(d.robot_id, None)
            self._sending.pop(d.robot_id, None)
            self._unread.add(d.robot_id)
            self._wake.set()

    def _after(
        self,
        d: DeliveryRecord,
        number: int,
        error: str | None,
        unreachable: bool,
        state: DeliveryState | None,
        latency_s: float,
    ) -> None:
        """Count the attempt and plan what follows it."""
        loop = asyncio.get_running_loop()
        if error is None:
            self._counts["delivered"].inc()
            self._latency.observe(max(0.0, latency_s))
            self._retries.pop(d.robot_id, None)
            if self._failing:
                log.info(
                    "Alert webhook %d (%s) delivers again, after %d failed attempts.",
                    self.hook.index,
                    self.hook.host,
                    self._failing,
                )
                self._failing = 0
            # The receiver is back: the deliveries waiting out a back-off because it did
            # not answer go now, not at their retry time.
            now = loop.time()
            for robot_id, retry in self._retries.items():
                if retry.unreachable:
                    self._retries[robot_id] = _Retry(retry.delivery_id, now, True)
            return
        self._counts["failed"].inc()
        if self._failing == 0:
            log.warning(
                "Alert webhook %d (%s): a delivery failed (%s); retrying with back-off.",
                self.hook.index,
                self.hook.host,
                error,
            )
        self._failing += 1
        if state is DeliveryState.PENDING:
            wait_s = backoff_s(number, self.policy, self._rng.random())
            self._retries[d.robot_id] = _Retry(d.id, loop.time() + wait_s, unreachable)
            return
        self._retries.pop(d.robot_id, None)
        if state is DeliveryState.GIVEN_UP:
            self._counts["given_up"].inc()

    async def _post(self, body: bytes, headers: dict[str, str]) -> tuple[str | None, bool]:
        """POST one attempt: (None, False) on a 2xx, else the error and whether the receiver
        looks unreachable (no answer, or 408, 429, 5xx) rather than refusing this alert."""
        timeout_s = self.policy.timeout_s
        try:
            async with (
                asyncio.timeout(timeout_s),
                self._client.stream("POST", self.hook.url, content=body, headers=headers) as answer,
            ):
                shown = await _read_some(answer)
        except (TimeoutError, httpx.TimeoutException):
            return f"No answer within {timeout_s:g} s.", True
        except httpx.HTTPError as exc:
            return self._described(exc), True
        status = answer.status_code
        if 200 <= status < 300:
            return None, False
        said = f"HTTP {status} {answer.reason_phrase}".strip()
        error = f"{said}: {shown}" if shown else f"{said}."
        return error, status >= 500 or status in BUSY_STATUSES

    def _described(self, exc: Exception) -> str:
        text = str(exc).replace(self.hook.url, self.hook.shown) or "no detail"
        return f"{type(exc).__name__}: {text}"


async def _read_some(answer: httpx.Response) -> str:
    """The start of an answer's body, on one line (read up to MAX_ANSWER_BYTES, so that a
    short answer leaves its connection reusable and a long one costs nothing)."""
    got = bytearray()
    async for chunk in answer.aiter_bytes():
        got += chunk
        if len(got) >= MAX_ANSWER_BYTES:
            break
    text = " ".join(got[: ANSWER_SHOWN_CHARS * 4].decode("utf-8", "replace").split())
    return text[:ANSWER_SHOWN_CHARS]


class _RobotOf(msgspec.Struct):
    """Of an alert the hub streams, what the senders need: whose it is."""

    robot_id: str


class AlertWebhooks:
    """Every configured webhook's sender, told of each alert the hub streams."""

    def __init__(
        self,
        hooks: tuple[Webhook, ...],
        policy: DeliveryPolicy,
        store: Store,
        hub: Hub,
        clock: Clock,
        metrics: Metrics,
        history_days: float,
    ) -> None:
        self._store = store
        self._hub = hub
        self._hooks = hooks
        self.senders = [
            WebhookSender(hook, policy, store, clock, metrics, history_days) for hook in hooks
        ]
        self._sub: Subscription | None = None
        self._feed: asyncio.Task[None] | None = None

    async def start(self) -> None:
        """Give up the deliveries to webhooks no longer configured, then deliver."""
        dropped = await self._store.call(
            partial(deliveries.give_up_unconfigured, configured=[h.key for h in self._hooks])
        )
        if dropped:
            log.warning(
                "%d pending alert deliveries were to webhooks no longer configured: given up.",
                dropped,
            )
        if self.senders:
            # Subscribed before the senders' first reads: an alert raised after this is news.
            self._sub = self._hub.subscribe("alerts")
            self._feed = asyncio.create_task(
                self._wake_on_alerts(self._sub), name="ontime-webhooks"
            )
        for sender in self.senders:
            hook = sender.hook
            log.info("Alert webhook %d: %s, signed.", hook.index, hook.shown)
            if sends_in_clear(hook.url):
                log.warning(
                    "Alert webhook %d (%s) is plain http to another machine: its alerts "
                    "cross the network unencrypted (signed, but readable). Prefer https.",
                    hook.index,
                    hook.host,
                )
            sender.start()

    async def _wake_on_alerts(self, sub: Subscription) -> None:
        """Tell the senders whose alerts were raised (they are in the store by then: the
        fleet submits an alert's write before it streams it). The alerts themselves are
        read from the store; should the hub drop some, or one not be read, the senders
        read every robot again."""
        decode = msgspec.json.Decoder(_RobotOf).decode
        dropped = 0
        while not sub.closed:
            await sub.wait()
            robots: set[str] = set()
            lost = False
            for text in sub.drain():
                try:
                    robots.add(decode(text).robot_id)
                except msgspec.DecodeError:
                    lost = True
            lost, dropped = lost or sub.dropped > dropped, sub.dropped
            for sender in self.senders:
                if lost:
                    sender.read_all()
                sender.raised(robots)

    async def stop(self) -> None:
        if self._sub is not None:
            self._hub.unsubscribe("alerts", self._sub)
        if self._feed is not None:
            self._feed.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._feed
        await asyncio.gather(*(s.stop() for s in self.senders))
