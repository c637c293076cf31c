"""The text/csv answers: when a client asks for one, and the tables they hold."""

from __future__ import annotations

import csv
import io
from collections.abc import AsyncIterator, Iterable, Sequence

import msgspec
from fastapi import Request, Response
from fastapi.responses import StreamingResponse

from service.api.responses import Responses
from service.schemas import LatenessReport, MissionPublic, TraceSample
from service.store.records import TelemetryRecord

CSV = "text/csv"


JSON = "application/json"


def accepted_q(accept: str, media: str) -> float | None:
    """The quality `accept` (an Accept header's value) gives `media` (type/subtype): that of
    its most specific range (type/subtype, then type/*, then */*), None if none matches."""
    kind = media.split("/", 1)[0]
    best: tuple[int, float] | None = None
    for item in accept.lower().split(","):
        rng, *params = (part.strip() for part in item.split(";"))
        if rng == media:
            rank = 3
        elif rng == f"{kind}/*":
            rank = 2
        elif rng == "*/*":
            rank = 1
        else:
            continue
        q = 1.0
        for param in params:
            name, _, value = param.partition("=")
            if name.strip() == "q":
                try:
                    q = min(max(float(value), 0.0), 1.0)
                except ValueError:
                    q = 0.0
        if best is None or rank > best[0]:
            best = (rank, q)
    return None if best is None else best[1]


def wants_csv(request: Request) -> bool:
    """Whether the `Accept` header names text/csv with a quality above 0 and at least that
    of JSON. JSON stays the default: `*/*` or `text/*` alone, or `text/csv;q=0`, is JSON."""
    accept = request.headers.get("accept", "").lower()
    if not any(item.split(";")[0].strip() == CSV for item in accept.split(",")):
        return False
    csv_q = accepted_q(accept, CSV) or 0.0
    return csv_q > 0 and csv_q >= (accepted_q(accept, JSON) or 0.0)


def csv_doc(example: str) -> Responses:
    """The OpenAPI entry of a 200 that also answers text/csv."""
    return {
        200: {
            "description": f"JSON, or with `Accept: {CSV}` the same as CSV with a header row.",
            "content": {CSV: {"schema": {"type": "string"}, "example": example}},
        }
    }


def csv_response(
    header: Sequence[str], rows: Iterable[Sequence[object]], headers: dict[str, str] | None = None
) -> Response:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(header)
    for row in rows:
        writer.writerow(["" if v is None else v for v in row])
    return Response(out.getvalue(), media_type=f"{CSV}; charset=utf-8", headers=headers)


MISSION_COLUMNS = (
    "id",
    "robot_id",
    "status",
    "policy",
    "created_at",
    "start_at",
    "due_at",
    "deadline_at",
    "predicted_start_at",
    "predicted_end_at",
    "started_at",
    "ended_at",
    "deadline_s",
    "margin_s",
    "predicted_lateness_s",
    "lateness_s",
    "causes",
    "reason",
)


def mission_rows(missions: Iterable[MissionPublic]) -> Iterable[list[object]]:
    """One row per mission; `causes` as `cause=share_s` pairs joined by `;`."""
    for m in missions:
        fields = m.model_dump()
        fields["causes"] = ";".join(f"{c.cause}={c.lateness_share_s:.3f}" for c in m.causes)
        yield [fields[c] for c in MISSION_COLUMNS]


TRACE_COLUMNS = (
    "t_s",
    "time",
    "x",
    "y",
    "theta",
    "speed_mps",
    "v_ref_mps",
    "margin_s",
    "lateness_s",
    "mode",
    "leg",
)


# A trace sample's fields in the order of `TraceSample` (the JSON answer's).
TRACE_FIELDS = tuple(TraceSample.model_fields)


def _sample(t: TelemetryRecord) -> dict[str, object]:
    return {f: getattr(t, f) for f in TRACE_FIELDS}


def trace_json(mission_id: str, pages: AsyncIterator[list[TelemetryRecord]]) -> Response:
    """A `MissionTrace` written page by page as the store reads it (bounded memory for a
    trace of any length): the same document as the model's, in chunks."""

    async def body() -> AsyncIterator[bytes]:
        yield b'{"mission_id":' + msgspec.json.encode(mission_id) + b',"samples":['
        first = True
        async for page in pages:
            if page:
                chunk = msgspec.json.encode([_sample(t) for t in page])[1:-1]
                yield chunk if first else b"," + chunk
                first = False
        yield b"]}"

    return StreamingResponse(body(), media_type=JSON)


def trace_csv(pages: AsyncIterator[list[TelemetryRecord]]) -> Response:
    """The trace as CSV (`TRACE_COLUMNS`), page by page as the store reads it."""

    async def body() -> AsyncIterator[str]:
        yield ",".join(TRACE_COLUMNS) + "\n"
        async for page in pages:
            out = io.StringIO()
            writer = csv.writer(out, lineterminator="\n")
            for t in page:
                writer.writerow(
                    ["" if v is None else v for v in (getattr(t, c) for c in TRACE_COLUMNS)]
                )
            yield out.getvalue()

    return StreamingResponse(body(), media_type=f"{CSV}; charset=utf-8")


LATENESS_COLUMNS = (
    "group",
    "key",
    "missions",
    "completed",
    "on_time",
    "late",
    "mean_lateness_s",
    "p95_lateness_s",
    "max_lateness_s",
    "lateness_share_s",
    "delay_s",
)


def lateness_rows(report: LatenessReport) -> Iterable[list[object]]:
    """One row per robot, per listed cause and per zone (`group` says which; `key` names
    it), and one of the causes not listed (`other_causes`; `key` says how many)."""
    for r in report.robots:
        yield [
            "robot",
            r.robot_id,
            r.missions,
            r.completed,
            r.on_time,
            r.late,
            r.mean_lateness_s,
            r.p95_lateness_s,
            r.max_lateness_s,
            sum(r.lateness_by_kind_s.values()),
            sum(r.delay_by_cause_s.values()),
        ]
    for c in report.by_cause:
        yield ["cause", c.cause, c.missions, None, None, None, None, None, None,
               c.lateness_share_s, c.delay_s]  # fmt: skip
    o = report.other_causes
    yield ["other_causes", o.causes, o.missions, None, None, None, None, None, None,
           o.lateness_share_s, o.delay_s]  # fmt: skip
    for z in report.by_zone:
        yield ["zone", z.zone, z.missions, None, None, None, None, None, None,
               z.lateness_share_s, z.delay_s]  # fmt: skip
