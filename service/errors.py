"""The service's own errors, each mapped to one HTTP status by the app."""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import TYPE_CHECKING, NotRequired, TypedDict

if TYPE_CHECKING:
    from sim.planning import LegProblem

from service.door import Refusal


class ServiceError(Exception):
    status_code = 400

    def __init__(self, detail: str) -> None:
        super().__init__(detail)
        self.detail = detail


class NotFound(ServiceError):
    status_code = 404


class Conflict(ServiceError):
    status_code = 409


class Refused(ServiceError):
    """The door's refusal (service.door.Refusal) raised where a route or an action checks."""

    def __init__(self, refusal: Refusal) -> None:
        super().__init__(refusal.detail)
        self.status_code = refusal.status
        self.headers: dict[str, str] = dict(refusal.headers)


class FieldError(TypedDict):
    """One error of a 422, in FastAPI's shape, naming a field."""

    type: str  # what kind of error: "value_error", "outside_map", ...
    loc: list[str | int]  # where: ["body", "waypoints", 1, "duration_s"]
    msg: str  # a sentence saying what is wrong
    input: object  # the value given there (None when it is the whole request's fault)
    ctx: NotRequired[dict[str, object]]  # the numbers the message is about


class Invalid(Exception):
    """A 422 in FastAPI's shape: a list of {type, loc, msg, input, ctx?} naming each field."""

    def __init__(self, errors: list[FieldError]) -> None:
        super().__init__("; ".join(str(e["msg"]) for e in errors))
        self.errors = errors


def field_error(
    loc: tuple[str | int, ...],
    msg: str,
    value: object = None,
    kind: str = "value_error",
    **ctx: object,
) -> FieldError:
    err: FieldError = {"type": kind, "loc": list(loc), "msg": msg, "input": value}
    if ctx:
        err["ctx"] = ctx
    return err


_FIELD_PART = re.compile(r"([A-Za-z_]+)(?:\[(\d+)\])?")


def field_loc(where: str) -> tuple[str | int, ...]:
    """'waypoints[1].duration_s' -> ('body', 'waypoints', 1, 'duration_s')."""
    loc: list[str | int] = ["body"]
    for part in where.split("."):
        match = _FIELD_PART.fullmatch(part)
        if match is None:
            loc.append(part)
            continue
        loc.append(match.group(1))
        if match.group(2) is not None:
            loc.append(int(match.group(2)))
    return tuple(loc)


def plan_errors(problems: Sequence[LegProblem], fallback: str) -> Invalid:
    """A 422 naming each problem of a plan (`fallback`: the message when none is listed)."""
    out = plan_error_list(problems)
    if not out:
        out.append(field_error(("body", "waypoints"), fallback, None, "invalid_plan"))
    return Invalid(out)


def plan_error_list(problems: Sequence[LegProblem]) -> list[FieldError]:
    """Each problem of a plan as a 422 error naming its field."""
    out = []
    for p in problems:
        ctx: dict[str, object] = {}
        if p.index is not None:
            ctx["leg"] = p.index
        if p.t_min_s is not None:
            ctx["t_min_s"] = round(float(p.t_min_s), 2)
        kind = "infeasible_leg" if p.t_min_s is not None else "invalid_plan"
        out.append(
            field_error(field_loc(p.field or "waypoints"), p.message, p.duration_s, kind, **ctx)
        )
    return out
