"""What a receiver gets: the body of a delivery, its headers, and the signature it checks.

The signature is the HMAC-SHA256 of the exact body bytes with the webhook's secret, in hex:
`X-Ontime-Signature: sha256=<hex>`. The body carries the delivery's id, its attempt and
when it was sent, so the signature covers them too: a receiver that refuses a body sent
long ago (its `sent_at`) refuses a replay, and one that keeps the ids it has taken
(`X-Ontime-Delivery`, the same on every attempt) takes each alert once.
"""

from __future__ import annotations

import hashlib
import hmac
import math
from collections.abc import Mapping

from service.clock import iso_from_unix
from service.store.db import dumps
from service.util import jsonable

SIGNATURE_HEADER = "X-Ontime-Signature"
TIMESTAMP_HEADER = "X-Ontime-Timestamp"  # Unix seconds, the body's `sent_at`
DELIVERY_HEADER = "X-Ontime-Delivery"  # the delivery's id: one alert to one webhook
ATTEMPT_HEADER = "X-Ontime-Attempt"  # 1 for the first attempt
SIGNATURE_SCHEME = "sha256"


def signature(secret: str, body: bytes) -> str:
    """The value of X-Ontime-Signature for `body`: `sha256=` and the HMAC's hex digest."""
    digest = hmac.new(secret.encode(), body, hashlib.sha256).hexdigest()
    return f"{SIGNATURE_SCHEME}={digest}"


def verify(secret: str, body: bytes, header: str | None) -> bool:
    """Whether `header` (X-Ontime-Signature as received) signs `body` with `secret`; in
    constant time, as a receiver should check it."""
    return header is not None and hmac.compare_digest(signature(secret, body), header)


def delivery_body(
    delivery_id: str, attempt: int, sent_unix: int, alert: Mapping[str, object]
) -> bytes:
    """The JSON body of one attempt: the delivery, and the alert as GET /alerts shows it
    (`deliveries` aside)."""
    return dumps(
        {
            "delivery_id": delivery_id,
            "attempt": attempt,
            "sent_at": iso_from_unix(sent_unix),
            "alert": jsonable(dict(alert)),
        }
    ).encode()


def delivery_headers(
    secret: str, body: bytes, delivery_id: str, attempt: int, sent_unix: int
) -> dict[str, str]:
    """The headers of one attempt (the client adds its User-Agent, ontime/<version>)."""
    return {
        "Content-Type": "application/json",
        DELIVERY_HEADER: delivery_id,
        ATTEMPT_HEADER: str(attempt),
        TIMESTAMP_HEADER: str(sent_unix),
        SIGNATURE_HEADER: signature(secret, body),
    }


def sent_second(unix_s: float) -> int:
    """The whole Unix second a delivery is stamped with (its header and its `sent_at`)."""
    return math.floor(unix_s)
