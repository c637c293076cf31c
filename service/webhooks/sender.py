"""The senders: each webhook's outbox delivered off the event loop's critical path.

Every alert is kept with a pending delivery to each webhook (service.store.deliveries), so
the outbox is the history itself: a restart resumes what was not delivered. A sender
scans its webhook's outbox when an alert is raised, an attempt ends or a retry is due, and
POSTs each robot's oldest pending delivery, several robots at once: a robot's next alert
is never sent before its previous one is delivered or given up, and robots do not wait for
each other. An attempt is bounded in time (a receiver that takes the connection and never
answers fails it), a failed one is retried with a doubling, jittered back-off, and a
delivery still pending once its alert is older than the history's retention is given up.
All of it is awaited on the event loop (sockets, and the store's writer thread), never
blocking it.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import random
from dataclasses import dataclass
from datetime import datetime
from functools import partial
from typing import Any

import httpx
import msgspec

from service.clock import Clock, iso_from_unix
from service.hub import Hub, Subscription
from service.metrics import DELIVERY_RESULTS, Metrics
from service.schemas.history import AlertPublic
from service.store import deliveries
from service.store.deliveries import Attempt, Scan
from service.store.history import retention_cutoff
from service.store.records import DueDelivery, StoredAlert
from service.store.writer import Store
from service.util import unix_of
from service.version import package_version
from service.webhooks.config import DeliveryPolicy, Webhook, sends_in_clear
from service.webhooks.signing import delivery_body, delivery_headers, sent_second
from service.webhooks.state import DeliveryState

log = logging.getLogger(__name__)

MAX_IN_FLIGHT = 8  # attempts under way per webhook: robots served side by side
SCAN_EVERY_S = 0.05  # [s] wall: the least time between two scans (a burst is one scan)
IDLE_SCAN_S = 60.0  # [s] wall: a scan at least this often, for the retention's give-ups
MAX_ANSWER_BYTES = 64 * 1024  # of an answer's body read (to keep its connection), no more
ANSWER_SHOWN_CHARS = 200  # of a refusal's body kept in the delivery's last error
STOP_GRACE_S = 2.0  # [s] wall: attempts under way at a stop may end within this
RESCAN_AFTER_ERROR_S = 5.0  # [s] wall: after a scan that failed
BUSY_STATUSES = frozenset({408, 429})  # with 5xx: the receiver is there but cannot take it


def backoff_s(failures: int, policy: DeliveryPolicy, jitter: float) -> float:
    """[s] The wait before the next attempt after `failures` (1 or more) failed ones:
    `retry_initial_s` doubled after each further failure, at most `retry_max_s`, and of
    that a random half to all (`jitter` in [0, 1)), so the robots' retries spread out."""
    doubled = policy.retry_initial_s * 2.0 ** min(max(failures, 1) - 1, 64)
    return min(policy.retry_max_s, doubled) * (0.5 + 0.5 * jitter)


def alert_json(stored: StoredAlert) -> dict[str, Any]:
    """The alert as GET /alerts shows it, without its deliveries (the body's `alert`)."""
    public = AlertPublic(id=stored.id, **msgspec.structs.asdict(stored.alert))
    return public.model_dump(mode="json", exclude={"deliveries"})


@dataclass(frozen=True, slots=True)
class _Retry:
    at: float  # [s] loop time of the next attempt
    unreachable: bool  # the receiver did not answer, or answered 408, 429 or 5xx


class WebhookSender:
    """Delivers one webhook's outbox, each robot's alerts in order."""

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
        self._attempts: dict[str, asyncio.Task[None]] = {}  # robot id -> its attempt
        self._sending: dict[str, DueDelivery] = {}  # robot id -> what that attempt sends
        self._retries: dict[str, _Retry] = {}  # delivery id -> when it is tried again
        # Deliveries whose attempt ended them (delivered, given up) while a scan may have
        # read them still pending: never started again on such a scan's word.
        self._ended: set[str] = set()
        self._task: asyncio.Task[None] | None = None
        self._failing = 0  # failed attempts in a row, for the logs
        self.pending = 0  # as the last scan counted

    def start(self) -> None:
        self._task = asyncio.create_task(self._run(), name=f"ontime-webhook-{self.hook.index}")

    def wake(self) -> None:
        """Scan the outbox soon: an alert was raised, or an attempt ended."""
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
                found = await self._scan()
            except RuntimeError:  # the store is closed: the service is stopping
                return
            except Exception:
                log.exception("Alert webhook %d: the outbox could not be read.", self.hook.index)
                found = None
            if found is None:
                wait_s = RESCAN_AFTER_ERROR_S
            else:
                next_at = self._start_due(found, loop.time())
                wait_s = IDLE_SCAN_S if next_at is None else max(0.0, next_at - loop.time())
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(wait_s):
                    await self._wake.wait()
            await asyncio.sleep(max(0.0, began + SCAN_EVERY_S - loop.time()))

    async def _scan(self) -> Scan:
        now = self._clock.unix_now()
        busy = [head.delivery.id for head in self._sending.values()]
        found = await self._store.call(
            partial(
                deliveries.scan,
                webhook=self.hook.key,
                before_iso=iso_from_unix(retention_cutoff(now, self._history_days)),
                busy=busy,
            )
        )
        if found.given_up:
            self._counts["given_up"].inc(found.given_up)
            log.warning(
                "Alert webhook %d (%s): %d deliveries given up, not delivered within the "
                "history's retention (%g days).",
                self.hook.index,
                self.hook.host,
                found.given_up,
                self._history_days,
            )
        self.pending = found.pending
        self._pending.set(found.pending)
        # What this scan no longer shows is settled in the history before it was read, and
        # every later scan reads later still.
        heads = {h.delivery.id for h in found.heads}
        self._retries = {k: v for k, v in self._retries.items() if k in heads}
        self._ended &= heads
        return found

    def _start_due(self, found: Scan, now: float) -> float | None:
        """Start the attempts that are due; the loop time of the next retry, if any."""
        next_at: float | None = None
        for head in found.heads:
            d = head.delivery
            if d.robot_id in self._attempts or d.id in self._ended:
                continue  # its attempt is under way (the robot's next waits), or it ended
            retry = self._retries.get(d.id)
            if retry is not None and retry.at > now:
                next_at = retry.at if next_at is None else min(next_at, retry.at)
                continue
            if len(self._attempts) >= MAX_IN_FLIGHT:
                break  # the end of an attempt wakes the scan again
            self._sending[d.robot_id] = head
            self._attempts[d.robot_id] = asyncio.create_task(
                self._attempt(head), name=f"ontime-webhook-{self.hook.index}-attempt"
            )
        return next_at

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
            self._after(d.id, number, error, unreachable, state, done - raised)
        except Exception:
            log.exception("Alert webhook %d: an attempt failed unexpectedly.", self.hook.index)
            wait_s = backoff_s(number, self.policy, self._rng.random())  # not at once, again
            self._retries[d.id] = _Retry(asyncio.get_running_loop().time() + wait_s, False)
        finally:
            self._attempts.pop(d.robot_id, None)
            self._sending.pop(d.robot_id, None)
            self.wake()

    def _after(
        self,
        delivery_id: str,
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
            self._retries.pop(delivery_id, None)
            self._ended.add(delivery_id)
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
            for key, retry in self._retries.items():
                if retry.unreachable:
                    self._retries[key] = _Retry(now, True)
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
            self._retries[delivery_id] = _Retry(loop.time() + wait_s, unreachable)
            return
        self._retries.pop(delivery_id, None)
        self._ended.add(delivery_id)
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


class AlertWebhooks:
    """Every configured webhook's sender, woken by each alert the hub streams."""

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
            # Subscribed before the first scans: an alert raised after this wakes one.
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
        while not sub.closed:
            await sub.wait()
            sub.drain()  # the alerts are read from the store: this is only the signal
            for sender in self.senders:
                sender.wake()

    async def stop(self) -> None:
        if self._sub is not None:
            self._hub.unsubscribe("alerts", self._sub)
        if self._feed is not None:
            self._feed.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._feed
        await asyncio.gather(*(s.stop() for s in self.senders))
