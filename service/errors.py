"""The service's own errors, each mapped to one HTTP status by the app."""

from __future__ import annotations

from typing import Any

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


class Invalid(Exception):
    """A 422 in FastAPI's shape: a list of {type, loc, msg, input, ctx?} naming each field."""

    def __init__(self, errors: list[dict[str, Any]]) -> None:
        super().__init__("; ".join(str(e["msg"]) for e in errors))
        self.errors = errors


def field_error(
    loc: tuple[str | int, ...], msg: str, value: Any = None, kind: str = "value_error", **ctx: Any
) -> dict[str, Any]:
    err: dict[str, Any] = {"type": kind, "loc": list(loc), "msg": msg, "input": value}
    if ctx:
        err["ctx"] = ctx
    return err
