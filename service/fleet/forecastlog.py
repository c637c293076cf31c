"""The forecasts kept for judging: each mission's forecast as its 201 said it, and one made
from its real start when its robot begins it (GET /history/forecast judges them)."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable
from functools import partial

from service.clock import Clock
from service.fleet.forecasts import ChainJob, Forecaster, Step
from service.fleet.state import MissionState
from service.store import forecasts as forecasts_db
from service.store.forecasts import ForecastAt, ForecastRecord
from service.store.writer import Store
from service.version import package_version
from sim.forecast import Forecast

log = logging.getLogger(__name__)


class ForecastLog:
    """Writes each mission's forecasts through the store's writer, off the event loop.

    `at_submit` stores the 201's forecast at once. `at_start` queues the mission; `run`
    (a task of the lifespan) forecasts it from where and when it really started, as the
    dry run forecasts a mission from its predicted start, in the forecast pool (awaited)
    with the obstacle model of the moment, and stores that."""

    def __init__(
        self,
        clock: Clock,
        store: Store,
        forecaster: Forecaster,
        model_missions: Callable[[], int],
    ) -> None:
        self.clock = clock
        self.store = store
        self.forecaster = forecaster
        self._model_missions = model_missions  # completed missions the model learned from
        self._version = package_version()
        self._started: asyncio.Queue[Step] = asyncio.Queue()

    def _record(
        self, mission_id: str, at: ForecastAt, fc: Forecast, learned: int
    ) -> ForecastRecord:
        shown = fc.public()  # the figures as the API shows them, rounded alike
        return ForecastRecord(
            mission_id=mission_id,
            at=at,
            made_unix=self.clock.unix_now(),
            p_late=float(shown["p_late"]),
            lateness_p50_s=float(shown["lateness_p50_s"]),
            lateness_p90_s=float(shown["lateness_p90_s"]),
            samples=int(shown["samples"]),
            model_missions=learned,
            ontime_version=self._version,
        )

    def at_submit(self, m: MissionState, fc: Forecast | None) -> None:
        """The forecast the mission's 201 carries (None: it had none, nothing is kept)."""
        if fc is not None:
            record = self._record(m.id, ForecastAt.SUBMIT, fc, self._model_missions())
            self.store.submit(partial(forecasts_db.insert, f=record))

    def at_start(self, m: MissionState) -> None:
        """The mission has started (its `started_world` and its plan on schedule are set):
        its forecast from that start is made by `run`."""
        if m.started_world is not None:
            # The mission at its start: the plan it runs (on its schedule), the deadline
            # fixed at submit, mission time 0 at its real start, no delay before it.
            self._started.put_nowait(
                Step(m.id, m.seed_key, m.plan, m.deadline_world, m.started_world)
            )

    async def run(self) -> None:
        """Forecast the started missions as they come, one at a time: one process of the
        pool at most, so that a request's forecast never waits behind a batch of them (a
        mission waiting its turn is still forecast from its real start)."""
        while True:
            st = await self._started.get()
            learned = self._model_missions()  # the model the forecast is made with
            try:
                ((fc,),) = await self.forecaster.chains([ChainJob(st.zero_world_s, (st,))])
            except Exception:  # a failed forecast must not stop the next ones
                log.exception("The forecast at start of mission %s failed.", st.mission_id,
                              extra={"mission_id": st.mission_id})  # fmt: skip
                continue
            record = self._record(st.mission_id, ForecastAt.START, fc, learned)
            self.store.submit(partial(forecasts_db.insert, f=record))
