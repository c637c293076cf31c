"""The service in this process: the real app, fleet and simulation on a clock the test moves.

`InProcessService` runs the ASGI app over httpx's ASGI transport on an event loop of the
test's own thread, with `InProcessBackend` in place of the worker processes: no server,
no subprocess, and simulated time passes only in `advance`.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from contextlib import AbstractAsyncContextManager
from dataclasses import replace
from pathlib import Path
from typing import Any, ClassVar

import httpx

from service.app import create_app
from service.clock import ManualClock
from service.fleet.core import Fleet
from service.fleet.forecastpool import ForecastPool
from service.hub import Subscription
from service.lifespan import DashboardFactory, Services, worker_config
from service.settings import Settings
from service.workers.backend import SimBackend
from service.workers.inprocess import InProcessBackend
from service.workers.sim import REAL_SIM


class SyncClient:
    """The few httpx.Client calls the tests make, run on the service's loop."""

    def __init__(self, service: InProcessService) -> None:
        self._service = service

    def request(self, method: str, url: str, **kw: Any) -> httpx.Response:
        s = self._service
        response = s.run(s.client.request(method, url, **kw))
        s.settle()
        return response

    def get(self, url: str, **kw: Any) -> httpx.Response:
        return self.request("GET", url, **kw)

    def post(self, url: str, **kw: Any) -> httpx.Response:
        return self.request("POST", url, **kw)

    def delete(self, url: str, **kw: Any) -> httpx.Response:
        return self.request("DELETE", url, **kw)


class InProcessService:
    """`forecast_pool`: the forecasts in processes of their own (by default they run on the
    test's loop, as each request comes: reproducible on a clock moved by hand).

    `databases` (set by the tests' `--db postgresql`) gives the history of a folder a
    PostgreSQL database of its own, the same one each time (a restart on the same folder
    finds its history, as on the folder's file); None: the folder's SQLite file."""

    databases: ClassVar[Callable[[Path], str] | None] = None

    def __init__(
        self,
        tmp_path: Path,
        sim: SimBackend = REAL_SIM,
        forecast_pool: ForecastPool | None = None,
        dashboard_factory: DashboardFactory | None = None,
        **overrides: Any,
    ) -> None:
        settings = Settings(
            db_path=tmp_path / "ontime.db",
            dashboard=False,
            workers=1,
            allow_hosts=("ontime.test",),  # the name the ASGI client below sends
            traffic_decider="thread",  # the decisions on the test's clock, in process
            forecast_workers=0,
        )
        if self.databases is not None and "db_path" not in overrides:
            settings = replace(settings, db_url=self.databases(tmp_path))
        self.settings = replace(settings, **overrides)
        self.clock = ManualClock(speed=self.settings.speed)
        self.backend = InProcessBackend(
            self.clock, sim, worker_config(self.settings, self.clock, 0), self.settings.workers
        )
        self.app = create_app(
            self.settings,
            sim,
            clock=self.clock,
            backend=self.backend,
            forecast_pool=forecast_pool,
            dashboard_factory=dashboard_factory,
        )
        self.loop = asyncio.new_event_loop()
        self._lifespan: AbstractAsyncContextManager[None] = self.app.router.lifespan_context(
            self.app
        )
        self.run(self._lifespan.__aenter__())
        # the traffic ticks are the test's (`advance`, on its clock), not the service's task
        # on wall time: a tick of that task would start decisions at instants the test does
        # not choose
        # Nor the retention job's: its writer jobs at start (the deletion, then the
        # decimation) would come between a test's own; tests run it by hand
        # (`fleet.retention`).
        for task in asyncio.all_tasks(self.loop):
            if task.get_name() in ("ontime-traffic", "ontime-retention"):
                task.cancel()
        self.client = httpx.AsyncClient(
            transport=httpx.ASGITransport(app=self.app), base_url="http://ontime.test"
        )
        self.http = SyncClient(self)
        self.settle()

    @property
    def services(self) -> Services:
        services: Services = self.app.state.services
        return services

    @property
    def fleet(self) -> Fleet:
        return self.services.fleet

    def run(self, coro: Any) -> Any:
        return self.loop.run_until_complete(coro)

    def settle(self) -> None:
        """Let the workers take their commands and the fleet their records."""
        self.backend.pump()
        self.run(asyncio.sleep(0))

    def advance(self, seconds: float) -> None:
        """Move simulated time by `seconds`; the robots step, the fleet hears of it."""
        self.backend.advance(seconds)
        self.fleet.tick()
        # the service's own traffic task, on the test's clock: its decision is waited for
        self.fleet.holdups.tick(settle=True)
        self.settle()

    def until(self, done: Callable[[], bool], within_s: float, step_s: float = 0.5) -> float:
        """Advance until `done()`; the simulated seconds it took (fails after `within_s`)."""
        t = 0.0
        while not done():
            if t >= within_s:
                raise AssertionError(f"Not done after {within_s} s of simulated time.")
            self.advance(step_s)
            t += step_s
        return t

    def subscribe(self, topic: str = "telemetry") -> Subscription:
        return self.services.hub.subscribe(topic)  # type: ignore[arg-type]

    def close(self) -> None:
        self.run(self.client.aclose())
        self.run(self._lifespan.__aexit__(None, None, None))
        self.loop.close()
