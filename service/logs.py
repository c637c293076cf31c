"""The service's log lines: readable text by default, or one JSON object per line.

Every HTTP request and WebSocket gets a request id (the caller's `X-Request-ID` when it is
a sane one, else a new one), echoed in the response's `X-Request-ID` and carried by every
log line written while it is served, uvicorn's access line included. A line about a robot
or a mission carries its `robot_id` / `mission_id` (passed as `extra`).
"""

from __future__ import annotations

import logging
import logging.config
import re
import uuid
from contextvars import ContextVar

from pythonjsonlogger.json import JsonFormatter
from starlette.types import ASGIApp, Message, Receive, Scope, Send

LOG_FORMATS = ("text", "json")
TEXT_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"  # the readable default
REQUEST_ID_HEADER = "x-request-id"
# what a caller's id may be: short, and nothing that could forge a log line or a header
SANE_REQUEST_ID = re.compile(r"[A-Za-z0-9._:/+=-]{1,128}")

request_id: ContextVar[str | None] = ContextVar("ontime_request_id", default=None)


def request_id_of(given: str | None) -> str:
    """The caller's id when it is a sane one, else a new one."""
    if given is not None and SANE_REQUEST_ID.fullmatch(given):
        return given
    return uuid.uuid4().hex


class RequestId:
    """ASGI middleware, the outermost: the request's id for its log lines and its answer's
    `X-Request-ID` header (a refusal's included; a WebSocket's on its accept)."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        given = None
        for name, value in scope.get("headers", ()):
            if name.lower() == REQUEST_ID_HEADER.encode():
                given = value.decode("latin-1")
                break
        rid = request_id_of(given)
        header = (REQUEST_ID_HEADER.encode(), rid.encode())

        async def send_with_id(message: Message) -> None:
            if message["type"] in (
                "http.response.start",
                "websocket.accept",
                "websocket.http.response.start",
            ):
                message = {**message, "headers": [*message.get("headers", ()), header]}
            await send(message)

        token = request_id.set(rid)
        try:
            await self.app(scope, receive, send_with_id)
        finally:
            request_id.reset(token)


class ContextFields(logging.Filter):
    """Adds the request id in force to a record, and the fields of uvicorn's access line."""

    def filter(self, record: logging.LogRecord) -> bool:
        rid = request_id.get()
        if rid is not None and not hasattr(record, "request_id"):
            record.request_id = rid
        record.__dict__.pop("color_message", None)  # uvicorn's terminal copy of the message
        args = record.args
        if record.name == "uvicorn.access" and isinstance(args, tuple) and len(args) == 5:
            record.client, record.method, record.path, _, record.status = args
        return True


def json_formatter() -> logging.Formatter:
    """One JSON object per record: time (ISO 8601 UTC), level, logger, message, then the
    record's extra fields (robot_id, mission_id, request_id, ...)."""
    return JsonFormatter(
        "{levelname}{name}{message}",
        style="{",
        rename_fields={"levelname": "level", "name": "logger"},
        timestamp="time",
    )


def configure_json_logging(level: str) -> None:
    """The root logger's one handler on stderr, a JSON object per line; uvicorn's loggers
    (its access log too) go through it when uvicorn is given no log config of its own."""
    logging.config.dictConfig(
        {
            "version": 1,
            "disable_existing_loggers": False,
            "filters": {"context": {"()": f"{__name__}.ContextFields"}},
            "formatters": {"json": {"()": f"{__name__}.json_formatter"}},
            "handlers": {
                "stderr": {
                    "class": "logging.StreamHandler",
                    "stream": "ext://sys.stderr",
                    "formatter": "json",
                    "filters": ["context"],
                }
            },
            "root": {"handlers": ["stderr"], "level": level.upper()},
            # uvicorn's own, with no handlers of their own: theirs is the root's
            "loggers": {
                name: {"handlers": [], "propagate": True}
                for name in ("uvicorn", "uvicorn.error", "uvicorn.access")
            },
        }
    )
