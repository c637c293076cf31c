"""Small pure helpers shared by the service: plain JSON values, percentiles, ids, times."""

from __future__ import annotations

import hashlib
import math
import secrets
from datetime import UTC, datetime

from service.jsontypes import JSONValue


def finite(v: float | None) -> float | None:
    """`v`, or None when it is NaN or infinite."""
    if v is None or not math.isfinite(v):
        return None
    return v


def jsonable(value: object) -> JSONValue:
    """Plain JSON values: numpy scalars to floats, tuples to lists, NaN and inf to None.

    It takes whatever a navigator event carries in its data (a dict gives an object: see
    `jsonable_fields`); anything else JSON has no value for becomes its `str`."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        return finite(float(value))
    if hasattr(value, "item"):  # numpy scalar
        scalar: object = value.item()
        return jsonable(scalar)
    if hasattr(value, "tolist"):  # numpy array
        items: object = value.tolist()
        return jsonable(items)
    return str(value)


def jsonable_fields(data: dict[str, object]) -> dict[str, object]:
    """`jsonable(data)` for a dict, typed as one: each value a plain JSON value."""
    return {str(k): jsonable(v) for k, v in data.items()}


def percentile(values: list[float], q: float) -> float:
    """The q-th percentile, linear between closest ranks (numpy's default)."""
    xs = sorted(values)
    pos = (len(xs) - 1) * q / 100.0
    lo = math.floor(pos)
    hi = min(lo + 1, len(xs) - 1)
    return xs[lo] + (xs[hi] - xs[lo]) * (pos - lo)


def new_id(prefix: str) -> str:
    return f"{prefix}-{secrets.token_hex(6)}"


def unix_of(dt: datetime) -> float:
    """Unix seconds; a time without a zone is taken as UTC, the zone of the whole API."""
    if dt.tzinfo is None:
        dt = dt.replace(tzinfo=UTC)
    return dt.timestamp()


def body_hash(raw: bytes) -> str:
    """The digest an Idempotency-Key is bound to."""
    return hashlib.sha256(raw).hexdigest()
