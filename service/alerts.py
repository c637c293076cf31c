"""The alert engine: margin crossings with hysteresis, lateness, completions, worker faults."""

from __future__ import annotations

from dataclasses import dataclass

from service.messages import AlertMsg
from service.schemas import AlertType

Alert = AlertMsg

ON_TIME_TOLERANCE_S = 0.1  # [s] a mission that ends this late or less is on time


@dataclass(slots=True)
class _MissionAlertState:
    negative: bool = False  # inside a margin_negative episode
    late_sent: bool = False


def _fmt(value: float) -> str:
    return f"{value:.1f}"


class AlertEngine:
    """Turns a running mission's margin samples into alerts.

    margin_negative fires when the margin drops below `enter_s` (0: late even if nothing
    else happens); it re-arms only once the margin has climbed back to `recover_s`, which
    sends margin_recovered. A margin hovering at zero therefore sends one alert, not a
    flood. mission_late fires once per mission: when its deadline passes before it ends,
    or when it ends late.
    """

    def __init__(self, enter_s: float = 0.0, recover_s: float = 0.5) -> None:
        if recover_s <= enter_s:
            raise ValueError(
                f"recover_s ({recover_s}) must be above enter_s ({enter_s}) for hysteresis."
            )
        self.enter_s = enter_s
        self.recover_s = recover_s
        self._state: dict[str, _MissionAlertState] = {}
        self._predicted_late: set[str] = set()  # queued missions inside such an episode

    def is_negative(self, mission_id: str) -> bool:
        st = self._state.get(mission_id)
        return st is not None and st.negative

    def on_sample(
        self,
        robot_id: str,
        mission_id: str,
        t_s: float,
        time: str,
        margin_s: float | None,
        deadline_s: float,
    ) -> list[Alert]:
        st = self._state.setdefault(mission_id, _MissionAlertState())
        out: list[Alert] = []
        if margin_s is not None:
            late_by = max(0.0, -margin_s)
            if not st.negative and margin_s < self.enter_s:
                st.negative = True
                out.append(
                    _alert(
                        "margin_negative",
                        robot_id,
                        mission_id,
                        t_s,
                        time,
                        margin_s,
                        (
                            f"Robot {robot_id} will be {_fmt(late_by)} s late on mission "
                            f"{mission_id} even at its max limits (margin {_fmt(margin_s)} s)."
                            if late_by >= 0.05
                            else f"Robot {robot_id} has no margin left on mission {mission_id}: "
                            "any further delay makes it late, even at its max limits."
                        ),
                    )
                )
            elif st.negative and margin_s >= self.recover_s:
                st.negative = False
                out.append(
                    _alert(
                        "margin_recovered",
                        robot_id,
                        mission_id,
                        t_s,
                        time,
                        margin_s,
                        f"Robot {robot_id} can make its deadline on mission {mission_id} "
                        f"again (margin {_fmt(margin_s)} s).",
                    )
                )
        if t_s > deadline_s and not st.late_sent:
            st.late_sent = True
            out.append(
                _alert(
                    "mission_late",
                    robot_id,
                    mission_id,
                    t_s,
                    time,
                    margin_s,
                    f"Mission {mission_id} on robot {robot_id} passed its deadline "
                    f"({_fmt(deadline_s)} s) before reaching its last waypoint.",
                )
            )
        return out

    def on_completed(
        self, robot_id: str, mission_id: str, t_s: float | None, time: str, lateness_s: float
    ) -> list[Alert]:
        st = self._state.pop(mission_id, _MissionAlertState())
        out: list[Alert] = []
        late = lateness_s > ON_TIME_TOLERANCE_S
        if late and not st.late_sent:
            out.append(
                _alert(
                    "mission_late",
                    robot_id,
                    mission_id,
                    t_s,
                    time,
                    -lateness_s,
                    f"Mission {mission_id} on robot {robot_id} ended {_fmt(lateness_s)} s late.",
                )
            )
        verdict = f"{_fmt(lateness_s)} s late" if late else "on time"
        out.append(
            _alert(
                "mission_completed",
                robot_id,
                mission_id,
                t_s,
                time,
                -lateness_s,
                f"Mission {mission_id} on robot {robot_id} completed {verdict}.",
            )
        )
        return out

    def on_worker_failed(
        self,
        robot_id: str,
        mission_id: str | None,
        t_s: float | None,
        time: str,
        margin_s: float | None,
        message: str,
    ) -> list[Alert]:
        return [_alert("worker_failed", robot_id, mission_id, t_s, time, margin_s, message)]

    def on_prediction(
        self, robot_id: str, mission_id: str, time: str, margin_s: float, why: str
    ) -> list[Alert]:
        """A queued mission's predicted margin: mission_predicted_late when it drops below
        `enter_s`, before the mission starts; it re-arms once the margin is back at
        `recover_s`. `why`: what makes it late, said in the alert."""
        out: list[Alert] = []
        if mission_id not in self._predicted_late and margin_s < self.enter_s:
            self._predicted_late.add(mission_id)
            out.append(
                _alert(
                    "mission_predicted_late",
                    robot_id,
                    mission_id,
                    None,
                    time,
                    margin_s,
                    f"Mission {mission_id} on robot {robot_id} is predicted "
                    f"{_fmt(max(0.0, -margin_s))} s late before it starts (margin "
                    f"{_fmt(margin_s)} s): {why}",
                )
            )
        elif mission_id in self._predicted_late and margin_s >= self.recover_s:
            self._predicted_late.discard(mission_id)
        return out

    def left_queue(self, mission_id: str) -> None:
        """The mission started: its margin is the running one's from now on."""
        self._predicted_late.discard(mission_id)

    def forget(self, mission_id: str) -> None:
        self._state.pop(mission_id, None)
        self._predicted_late.discard(mission_id)


def _alert(
    kind: AlertType,
    robot_id: str,
    mission_id: str | None,
    t_s: float | None,
    time: str,
    margin_s: float | None,
    message: str,
) -> Alert:
    return AlertMsg(
        type=kind,
        robot_id=robot_id,
        mission_id=mission_id,
        t_s=t_s,
        time=time,
        margin_s=margin_s,
        predicted_lateness_s=None if margin_s is None else max(0.0, -margin_s),
        message=message,
    )
