"""A real webhook receiver for the tests: a stdlib HTTP server on 127.0.0.1, in a thread.

It checks each delivery's signature as a receiver in the field would, keeps what it took
(the deliveries it answered 2xx), and can be slow (answer each after `delay_s`), hang (take
the connection and the body, never answer) or be down (nobody listening on its port).
"""

from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

from service.webhooks.signing import (
    ATTEMPT_HEADER,
    DELIVERY_HEADER,
    SIGNATURE_HEADER,
    TIMESTAMP_HEADER,
    verify,
)
from tests.service.conftest import free_port


@dataclass(frozen=True)
class Taken:
    """A delivery the receiver answered 200, as it came."""

    delivery_id: str  # X-Ontime-Delivery
    attempt: int  # X-Ontime-Attempt
    timestamp: int  # X-Ontime-Timestamp
    signed: bool  # X-Ontime-Signature is the body's HMAC with the secret
    body: dict[str, Any]

    @property
    def alert(self) -> dict[str, Any]:
        alert: dict[str, Any] = self.body["alert"]
        return alert


class Receiver:
    def __init__(self, secret: str, port: int | None = None) -> None:
        self.secret = secret
        self.port = port if port is not None else free_port()
        self.url = f"http://127.0.0.1:{self.port}/ontime/alerts"
        self.taken: list[Taken] = []
        self.held = 0  # requests taken in while hanging, never answered
        self.delay_s = 0.0  # [s] wall: how long it takes to answer each request
        self._lock = threading.Lock()
        self._hanging = threading.Event()
        self._released = threading.Event()
        self._server: ThreadingHTTPServer | None = None

    def __enter__(self) -> Receiver:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> None:
        receiver = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:
                body = self.rfile.read(int(self.headers.get("Content-Length", "0")))
                if receiver._hanging.is_set():
                    with receiver._lock:
                        receiver.held += 1
                    receiver._released.wait(120)
                    self.close_connection = True  # and no answer at all
                    return
                time.sleep(receiver.delay_s)
                taken = Taken(
                    delivery_id=self.headers[DELIVERY_HEADER],
                    attempt=int(self.headers[ATTEMPT_HEADER]),
                    timestamp=int(self.headers[TIMESTAMP_HEADER]),
                    signed=verify(receiver.secret, body, self.headers[SIGNATURE_HEADER]),
                    body=json.loads(body),
                )
                with receiver._lock:
                    receiver.taken.append(taken)
                self.send_response(200)
                self.send_header("Content-Length", "0")
                self.end_headers()

            def log_message(self, format: str, *args: Any) -> None:
                pass

        self._released.clear()
        self._server = ThreadingHTTPServer(("127.0.0.1", self.port), Handler)
        self._server.daemon_threads = True
        threading.Thread(target=self._server.serve_forever, daemon=True).start()

    def stop(self) -> None:
        """Down: nobody listens on the port any more."""
        self._released.set()
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
            self._server = None

    def hang(self) -> None:
        """Take every connection and its request, and never answer it."""
        self._released.clear()
        self._hanging.set()

    def answer(self) -> None:
        """Answer again (the requests held meanwhile are dropped unanswered)."""
        self._hanging.clear()
        self._released.set()

    def deliveries(self) -> list[Taken]:
        with self._lock:
            return list(self.taken)
