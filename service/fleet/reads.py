"""Missions read back: one by id, live or stored; a page of them; the 201 a mission gets."""

from __future__ import annotations

from datetime import datetime

from service.clock import Clock, iso_from_unix
from service.errors import Conflict, NotFound
from service.fleet.chains import Chains
from service.fleet.dispatch import Draft
from service.fleet.state import MissionState
from service.fleet.status import MissionStatus
from service.fleet.views import Shown, mission_as, try_as, try_detail, try_public
from service.schemas import (
    DispatchPublic,
    ForecastPublic,
    MissionCreated,
    MissionDetail,
    MissionPublic,
    MissionWhatIf,
)
from service.store import missions as missions_db
from service.store.records import LegRecord, MissionRecord
from service.store.writer import Store
from service.util import unix_of
from sim.forecast import Forecast


class MissionReader:
    """What the API reads of the missions: the live state first, else the store."""

    def __init__(
        self, clock: Clock, store: Store, live: dict[str, MissionState], chains: Chains
    ) -> None:
        self.clock = clock
        self.store = store
        self.live = live  # queued and running, by id
        self.chains = chains

    def what_if(self, d: Draft, fc: Forecast, dispatch: DispatchPublic | None) -> MissionWhatIf:
        """What the 201 would say, from a record that is never stored."""
        record = MissionRecord(
            id="dry-run",
            robot_id=d.robot.id,
            status=MissionStatus.QUEUED,
            policy=d.spec.policy,
            start=d.spec.start,
            waypoints=d.spec.waypoints,
            disturbances=d.spec.disturbances,
            deadline_s=d.deadline_world - d.start_world,
            margin_start_s=d.margin_s,
            speed=self.clock.speed,
            margin_s=d.margin_s,
            created_at=iso_from_unix(self.clock.unix_now()),
            created_unix=self.clock.unix_now(),
            start_at=d.start_at_iso,
            expected_start_unix=self.clock.wall_of(d.start_world),
            due_at=d.due_iso,
            deadline_unix=d.deadline_unix,
            predicted_end_unix=self.clock.wall_of(d.end_world),
            predicted_lateness_s=d.predicted_lateness_s,
        )
        return mission_as(
            MissionWhatIf,
            record,
            [LegRecord.of_plan("dry-run", leg) for leg in d.plan.legs],
            forecast=ForecastPublic.model_validate(fc.public()),
            dispatch=dispatch,
        )

    def created_of(self, m: MissionState, fc: Forecast | None) -> MissionCreated:
        """The 201 of a live mission, with its forecast `fc`."""
        return mission_as(
            MissionCreated,
            m.record,
            m.legs,
            forecast=None if fc is None else ForecastPublic.model_validate(fc.public()),
            dispatch=m.dispatch,
        )

    async def created(self, mission_id: str) -> MissionCreated:
        """A mission as its 201 said it (an idempotent replay): its forecast now, while it
        is queued or running, and its dispatch while it is live."""
        m = self.live.get(mission_id)
        if m is not None:
            return self.created_of(m, await self.chains.forecast_of(m))
        return await self._shown(mission_id, MissionCreated, forecast=None, dispatch=None)

    async def _stored(self, mission_id: str, with_events: bool) -> missions_db.StoredMission | None:
        try:
            return await self.store.call(
                lambda conn: missions_db.get(conn, mission_id, with_events)
            )
        except missions_db.Unreadable:
            if mission_id in self.live:
                return None
            raise _unshowable(mission_id) from None

    async def get(self, mission_id: str) -> MissionPublic:
        return await self._shown(mission_id, MissionPublic)

    async def _shown(self, mission_id: str, model: type[Shown], **extra: object) -> Shown:
        """The mission as `model` shows it (`mission_as`), live or stored."""
        live = self.live.get(mission_id)
        if live is not None:
            return mission_as(model, live.record, live.legs, **extra)
        stored = await self._stored(mission_id, with_events=False)
        if stored is None:
            raise NotFound(f"There is no mission {mission_id!r}.")
        shown = try_as(model, stored.mission, stored.legs, **extra)
        if shown is None:
            raise _unshowable(mission_id)
        return shown

    async def detail(self, mission_id: str) -> MissionDetail:
        stored = await self._stored(mission_id, with_events=True)
        live = self.live.get(mission_id)
        if stored is None and live is None:
            raise NotFound(f"There is no mission {mission_id!r}.")
        events = stored.events or [] if stored is not None else []
        if live is not None:
            detail = try_detail(live.record, live.legs, events)
        else:
            assert stored is not None
            detail = try_detail(stored.mission, stored.legs, events)
        if detail is None:
            raise _unshowable(mission_id)
        if live is not None:
            fc = await self.chains.forecast_of(live)
            detail.forecast = None if fc is None else ForecastPublic.model_validate(fc.public())
        return detail

    async def page(
        self,
        robot_id: str | None,
        status: str | None,
        since: datetime | None,
        limit: int,
        before_seq: int | None,
    ) -> tuple[list[MissionPublic], int | None, int]:
        """A page of missions, the seq the next one starts before, and how many stored
        missions of this page could not be shown (each is logged)."""
        where = missions_db.MissionFilter(
            robot_id, status, None if since is None else unix_of(since), before_seq
        )
        found = await self.store.call(lambda conn: missions_db.page(conn, where, limit))
        out = []
        skipped = found.unreadable
        for stored in found.missions:
            live = self.live.get(stored.mission.id)
            rec, legs = (live.record, live.legs) if live else (stored.mission, stored.legs)
            shown = try_public(rec, legs)
            if shown is None:
                skipped += 1
            else:
                out.append(shown)
        return out, found.next_seq, skipped


def _unshowable(mission_id: str) -> Conflict:
    return Conflict(
        f"Mission {mission_id!r} is stored in a form this version cannot show; "
        "the service log has the details."
    )
