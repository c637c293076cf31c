"""A stateful fuzz of the API: random valid and invalid calls, restarts, and invariants.

Each example starts a real server (uvicorn, one worker process, the real simulation) on a
fresh database, then runs random steps: robots, missions (with cancel), obstacles, lists
with filters and cursors, history, raw bodies, and restarts on the same database. After
every step no answer was a 5xx, and every read and the /ws/telemetry snapshot still answer.

`ONTIME_FUZZ_STEPS` sets the budget: the number of steps in all (`make test` runs the
default, `make fuzz` a longer run).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import urllib.parse
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any, ClassVar

import httpx
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import (
    Bundle,
    RuleBasedStateMachine,
    consumes,
    invariant,
    multiple,
    precondition,
    rule,
    run_state_machine_as_test,
)
from websockets.sync.client import connect

from service.settings import Settings
from tests.service.conftest import REAL_SIM, ThreadedServer, free_port

DEFAULT_STEPS = 120
STEPS_PER_EXAMPLE = 30
STEPS_BETWEEN_RESTARTS = 8  # a restart costs about a second: not more often than this

# Free floor of the paper map, more than a robot's clearance apart.
SPOTS = [(x, y) for x in (0.0, 4.0, 8.0, 12.0, 16.0, 20.0) for y in (-10.0, -8.0, -6.0)]

GOOD_IDS = st.sampled_from(["a", "b", "c", "d", "e", "f"])
ROBOT_IDS = st.one_of(GOOD_IDS, st.text(max_size=70))  # mostly invalid: spaces, too long
WILD_FLOATS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -1.0, 1e6, 1e7, -1e7, 1e300, 7000.0, 7000.5]),
    st.integers(min_value=-(2**70), max_value=2**70),
)
NUMBERS = st.one_of(st.floats(-30, 30), WILD_FLOATS)


def seg(text: str) -> str:
    """`text` as one path segment, quoted (an empty one is a space, so the route stays)."""
    return urllib.parse.quote(text or " ", safe="")


def _iso(d: datetime, zone: str) -> str:
    return d.replace(tzinfo=None).isoformat() + zone


EDGE_TIMES = st.sampled_from(
    [
        "9999-12-31T23:59:59Z",
        "9999-12-31T23:59:59.999999+00:00",
        "9999-12-31T23:59:59.999999-14:00",
        "0001-01-01T00:00:00+14:00",
        "0001-01-01T00:00:00",
        "1969-12-31T23:59:59Z",
        "2999-12-31T23:59:59Z",
    ]
)
TIMES = st.one_of(
    EDGE_TIMES,
    st.builds(
        _iso,
        st.datetimes(min_value=datetime(1, 1, 1), max_value=datetime(9999, 12, 31, 23, 59, 59)),
        st.sampled_from(["", "Z", "+00:00", "+14:00", "-14:00"]),
    ),
    st.builds(
        lambda days: (datetime.now(UTC) + timedelta(days=days)).isoformat(),
        st.floats(-400, 800),
    ),
    st.text(max_size=30),
    st.integers(),
)
CURSORS = st.one_of(
    st.sampled_from(["9" * 19, "-1", "0", "007", "", "====", "c2VxOjA"]),
    st.builds(str, st.integers(min_value=-(2**80), max_value=2**80)),
    st.text(max_size=120),
)


def spot_waypoint() -> st.SearchStrategy[dict[str, Any]]:
    return st.builds(
        lambda p, theta, d: {"x": p[0], "y": p[1], "theta": theta, "duration_s": d},
        st.sampled_from(SPOTS),
        st.sampled_from([0.0, 1.57, -3.0]),
        st.one_of(st.floats(20, 120), st.floats(0.1, 8000)),
    )


WILD_WAYPOINT = st.fixed_dictionaries(
    {"x": NUMBERS, "y": NUMBERS, "theta": NUMBERS, "duration_s": NUMBERS},
    optional={"extra": st.integers()},
)
DISTURBANCES = st.lists(
    st.fixed_dictionaries(
        {"at_s": st.floats(0, 100), "width_m": st.floats(0.1, 3), "depth_m": st.floats(0.1, 3)},
        optional={
            "ahead_m": st.one_of(st.floats(0.5, 10), WILD_FLOATS),
            "x": NUMBERS,
            "y": NUMBERS,
            "lifetime_s": st.one_of(st.floats(1, 100), WILD_FLOATS),
        },
    ),
    max_size=3,
)


class Budget:
    """The steps run so far, across examples (for the note the test prints)."""

    steps = 0
    restarts = 0
    answers: ClassVar[dict[int, int]] = {}


class ServiceMachine(RuleBasedStateMachine):
    robots = Bundle("robots")
    missions = Bundle("missions")
    obstacles = Bundle("obstacles")
    cursors = Bundle("cursors")

    def __init__(self) -> None:
        super().__init__()
        self.dir = Path(tempfile.mkdtemp(prefix="ontime-fuzz-"))
        self.server: ThreadedServer | None = None
        self.http: httpx.Client | None = None
        self.since_restart = 0
        self._start()

    # --- the server ---------------------------------------------------------------

    def _start(self) -> None:
        s = Settings(
            db_path=self.dir / "ontime.db",
            port=free_port(),
            dashboard=False,
            workers=1,
            speed=50.0,
        )
        self.server = ThreadedServer(s, REAL_SIM).__enter__()
        self.base = f"http://127.0.0.1:{s.port}"
        self.http = httpx.Client(base_url=self.base, timeout=30)

    def _stop(self) -> None:
        if self.http is not None:
            self.http.close()
        if self.server is not None:
            self.server.__exit__(None, None, None)
        self.server, self.http = None, None

    def teardown(self) -> None:
        self._stop()
        shutil.rmtree(self.dir, ignore_errors=True)

    def call(self, method: str, path: str, **kw: Any) -> httpx.Response:
        assert self.http is not None
        Budget.steps += 1
        self.since_restart += 1
        if "json" in kw:  # with NaN and inf as JSON5 literals, which httpx refuses to send
            kw["content"] = json.dumps(kw.pop("json")).encode()
            kw["headers"] = {**kw.get("headers", {}), "content-type": "application/json"}
        r = self.http.request(method, path, **kw)
        Budget.answers[r.status_code] = Budget.answers.get(r.status_code, 0) + 1
        assert r.status_code < 500, f"{method} {path} {kw}: {r.status_code} {r.text}"
        return r

    # --- robots -------------------------------------------------------------------

    @rule(target=robots, rid=GOOD_IDS, spot=st.sampled_from(SPOTS), theta=st.floats(-3.2, 3.2))
    def add_robot_on_a_spot(self, rid: str, spot: tuple[float, float], theta: float) -> Any:
        pose = {"x": spot[0], "y": spot[1], "theta": theta}
        r = self.call("POST", "/robots", json={"id": rid, "pose": pose})
        return multiple(rid) if r.status_code == 201 else multiple()

    @rule(
        body=st.fixed_dictionaries(
            {
                "id": ROBOT_IDS,
                "pose": st.dictionaries(st.sampled_from(["x", "y", "theta", "z"]), NUMBERS),
            }
        )
    )
    def add_robot_anywhere(self, body: dict[str, Any]) -> None:
        self.call("POST", "/robots", json=body)

    @rule(rid=st.one_of(robots, ROBOT_IDS))
    def get_robot(self, rid: str) -> None:
        self.call("GET", f"/robots/{seg(rid)}")

    @rule(rid=consumes(robots))
    def delete_robot(self, rid: str) -> None:
        self.call("DELETE", f"/robots/{seg(rid)}")

    # --- missions -----------------------------------------------------------------

    @rule(
        target=missions,
        rid=robots,
        waypoints=st.lists(spot_waypoint(), min_size=1, max_size=4),
        start_at=st.one_of(
            st.none(),
            st.floats(-60, 120).map(
                lambda s: (datetime.now(UTC) + timedelta(seconds=s)).isoformat()
            ),
        ),
    )
    def post_a_plausible_mission(
        self, rid: str, waypoints: list[dict[str, Any]], start_at: str | None
    ) -> Any:
        body: dict[str, Any] = {"robot_id": rid, "waypoints": waypoints}
        if start_at is not None:
            body["start_at"] = start_at
        r = self.call("POST", "/missions", json=body)
        return multiple(r.json()["id"]) if r.status_code == 201 else multiple()

    @rule(
        target=missions,
        rid=robots,
        waypoints=st.lists(spot_waypoint(), min_size=1, max_size=2),
        start_at=TIMES,
    )
    def post_a_mission_at_any_time(
        self, rid: str, waypoints: list[dict[str, Any]], start_at: Any
    ) -> Any:
        body = {"robot_id": rid, "waypoints": waypoints, "start_at": start_at}
        r = self.call("POST", "/missions", json=body)
        return multiple(r.json()["id"]) if r.status_code == 201 else multiple()

    @rule(
        target=missions,
        rid=st.one_of(robots, ROBOT_IDS),
        waypoints=st.one_of(
            st.lists(spot_waypoint(), min_size=1, max_size=4),
            st.lists(WILD_WAYPOINT, max_size=3),
        ),
        start_at=st.one_of(st.none(), TIMES),
        policy=st.sampled_from(["asap", "deadline", "fastest"]),
        disturbances=st.one_of(st.just([]), DISTURBANCES),
        key=st.one_of(st.none(), st.sampled_from(["k1", "k2", ""])),
    )
    def post_mission(
        self,
        rid: str,
        waypoints: list[dict[str, Any]],
        start_at: Any,
        policy: str,
        disturbances: list[dict[str, Any]],
        key: str | None,
    ) -> Any:
        body: dict[str, Any] = {"robot_id": rid, "waypoints": waypoints, "policy": policy}
        if start_at is not None:
            body["start_at"] = start_at
        if disturbances:
            body["disturbances"] = disturbances
        headers = {"Idempotency-Key": key} if key is not None else {}
        r = self.call("POST", "/missions", json=body, headers=headers)
        return multiple(r.json()["id"]) if r.status_code in (200, 201) else multiple()

    @rule(mid=st.one_of(missions, st.text(max_size=70)))
    def get_mission(self, mid: str) -> None:
        self.call("GET", f"/missions/{seg(mid)}")

    @rule(mid=st.one_of(missions, st.text(max_size=70)))
    def cancel_mission(self, mid: str) -> None:
        self.call("POST", f"/missions/{seg(mid)}/cancel", json={})

    @rule(
        target=cursors,
        rid=st.one_of(st.none(), robots, ROBOT_IDS),
        status=st.one_of(st.none(), st.sampled_from(["queued", "failed", "done"])),
        since=st.one_of(st.none(), TIMES),
        limit=st.one_of(st.none(), st.integers(-5, 600), st.integers()),
        cursor=st.one_of(st.none(), CURSORS),
    )
    def list_missions(self, rid: Any, status: Any, since: Any, limit: Any, cursor: Any) -> Any:
        params = {
            k: v
            for k, v in {
                "robot_id": rid,
                "status": status,
                "since": since,
                "limit": limit,
                "cursor": cursor,
            }.items()
            if v is not None
        }
        r = self.call("GET", "/missions", params=params)
        nxt = r.json().get("next_cursor") if r.status_code == 200 else None
        return multiple(nxt) if nxt else multiple()

    @rule(cursor=cursors, limit=st.integers(1, 3))
    def follow_cursor(self, cursor: str, limit: int) -> None:
        self.call("GET", "/missions", params={"cursor": cursor, "limit": limit})

    # --- obstacles ----------------------------------------------------------------

    @rule(
        target=obstacles,
        body=st.one_of(
            st.fixed_dictionaries(
                {"x": NUMBERS, "y": NUMBERS},
                optional={"lifetime_s": st.floats(0.5, 60), "width_m": NUMBERS},
            ),
            st.fixed_dictionaries(
                {"robot_id": st.one_of(robots, ROBOT_IDS), "ahead_m": st.floats(0.5, 20)}
            ),
            st.dictionaries(st.text(max_size=10), NUMBERS, max_size=3),
        ),
    )
    def post_obstacle(self, body: dict[str, Any]) -> Any:
        r = self.call("POST", "/obstacles", json=body)
        return multiple(r.json()["id"]) if r.status_code == 201 else multiple()

    @rule(oid=st.one_of(consumes(obstacles), st.text(min_size=1, max_size=110)))
    def delete_obstacle(self, oid: str) -> None:
        self.call("DELETE", f"/obstacles/{seg(oid)}")

    # --- history, raw bodies, restarts --------------------------------------------

    @rule(
        rid=st.one_of(st.none(), robots, ROBOT_IDS),
        since=st.one_of(st.none(), TIMES),
        until=st.one_of(st.none(), TIMES),
    )
    def lateness(self, rid: Any, since: Any, until: Any) -> None:
        params = {k: v for k, v in {"robot_id": rid, "since": since, "until": until}.items()}
        self.call("GET", "/history/lateness", params={k: v for k, v in params.items() if v})

    @rule(
        rid=st.one_of(st.none(), robots, ROBOT_IDS),
        since=st.one_of(st.none(), TIMES),
        until=st.one_of(st.none(), TIMES),
    )
    def forecast_calibration(self, rid: Any, since: Any, until: Any) -> None:
        params = {k: v for k, v in {"robot_id": rid, "since": since, "until": until}.items()}
        self.call("GET", "/history/forecast", params={k: v for k, v in params.items() if v})

    @rule(
        path=st.sampled_from(["/robots", "/missions", "/obstacles", "/missions/x/cancel"]),
        content=st.one_of(st.binary(max_size=200), st.text(max_size=200).map(str.encode)),
        json_type=st.booleans(),
    )
    def raw_body(self, path: str, content: bytes, json_type: bool) -> None:
        ctype = "application/json" if json_type else "text/plain"
        self.call("POST", path, content=content, headers={"content-type": ctype})

    @precondition(lambda self: self.since_restart >= STEPS_BETWEEN_RESTARTS)
    @rule()
    def restart(self) -> None:
        """Stop the service and start it again on the same database file."""
        Budget.restarts += 1
        self.since_restart = 0
        self._stop()
        self._start()

    # --- what must hold after every step ------------------------------------------

    @invariant()
    def every_read_answers(self) -> None:
        if self.http is None:
            return
        for path in (
            "/missions",
            "/robots",
            "/obstacles",
            "/history/lateness",
            "/history/forecast",
        ):
            r = self.http.get(path)
            assert r.status_code == 200, f"GET {path}: {r.status_code} {r.text}"
        with connect(self.base.replace("http", "ws", 1) + "/ws/telemetry", open_timeout=30) as ws:
            first = json.loads(ws.recv(timeout=30))
        assert first["type"] == "snapshot", first


def test_random_calls_and_restarts_never_break_the_service() -> None:
    budget = os.environ.get("ONTIME_FUZZ_STEPS")
    steps = int(budget) if budget else DEFAULT_STEPS
    run_state_machine_as_test(
        ServiceMachine,
        settings=settings(
            # The default run is the same every time (a failure in `make test` is one
            # anybody can replay); a run with its own budget explores afresh.
            derandomize=budget is None,
            max_examples=max(1, steps // STEPS_PER_EXAMPLE),
            stateful_step_count=STEPS_PER_EXAMPLE,
            deadline=None,
            suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
        ),
    )
    print(
        f"\nstateful fuzz: {Budget.steps} calls, {Budget.restarts} restarts, "
        f"answers {dict(sorted(Budget.answers.items()))}"
    )
