"""Lateness by cause: a mission's predicted lateness, split over the causes as it grows.

The predicted lateness of a mission is max(0, −margin): it changes only while the
margin is negative, and once the mission ends it is the final lateness. Every change
of it is booked to the cause at work when it happened: at the start, the parts of the
late start (a due time already out of reach at submit and the robot's own start delay:
`start`; the wait behind the mission ahead: `queue:<id>`); while the robot deals with an
obstacle (from its detection to its clearing), that obstacle (`obstacle:<id>`, or
`robot:<id>` when it is another robot); while it yields to another robot, that robot
(`robot:<id>`), and already from the moment the traffic rules decide that wait (the
margin shows it then, before the robot brakes for it); otherwise `unknown`. The
shares therefore sum to the final lateness; a cause whose booked share came out negative
(the lateness fell back while it was at work) is shown with 0, the others scaled so that
the sum still holds. The delay of a cause is what it cost in all, absorbed or not.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from service.store.records import CauseShare
from sim.causes import UNKNOWN, Cause

START = "start"
# a wait the traffic rules have not confirmed yet (before their first decision on the
# robot's route): booked here until the wait names its robot, then moved to that robot
UNCONFIRMED = str(Cause.of_robot(""))


def queue_cause(mission_id: str) -> str:
    return f"queue:{mission_id}"


def obstacle_cause(obstacle_id: str) -> str:
    return str(Cause.of_obstacle(obstacle_id))


def robot_cause(robot_id: str) -> str:
    return str(Cause.of_robot(robot_id))


def describe(cause: str) -> str:
    met = Cause.parse(cause)
    if met is not None:
        return f"{met.kind} {met.id}"  # obstacle <id>, robot <id>
    kind, _, what = cause.partition(":")
    if kind == "queue":
        return f"its wait behind mission {what}"
    if cause == START:
        return "its late start"
    return "an unknown cause"


def _late(margin_s: float) -> float:
    return max(0.0, -margin_s)


@dataclass(slots=True)
class Attribution:
    """The causes of one mission's lateness, booked as its samples come."""

    lateness_s: float = 0.0  # [s] the predicted lateness booked so far
    current: str = UNKNOWN
    shares: dict[str, float] = field(default_factory=dict)  # insertion order: first seen
    delays: dict[str, float] = field(default_factory=dict)
    zones: dict[str, str | None] = field(default_factory=dict)
    expected: str | None = None  # a wait decided ahead, not yet begun by an event
    # when an unconfirmed wait ended unnamed (the order that ended it may be a wait for a
    # robot further on): mission time [s], and what `unknown` had been booked by then
    released: tuple[float, float] | None = None

    def _book(self, cause: str, lateness_s: float, zone: str | None = None) -> None:
        self.shares[cause] = self.shares.get(cause, 0.0) + lateness_s - self.lateness_s
        self.zones.setdefault(cause, zone)
        self.lateness_s = lateness_s

    def delayed(self, cause: str, delay_s: float, zone: str | None = None) -> None:
        """`cause` cost `delay_s` in all."""
        self.delays[cause] = self.delays.get(cause, 0.0) + max(0.0, delay_s)
        self.shares.setdefault(cause, 0.0)
        self.zones.setdefault(cause, zone)

    def started(
        self,
        submitted_margin_s: float,
        queue_s: float,
        ahead_id: str | None,
        start_delay_s: float,
        zone: str | None,
    ) -> None:
        """The mission started: predicted `submitted_margin_s` when submitted, it waited
        `queue_s` longer than predicted for the mission `ahead_id`, then `start_delay_s`
        more (negative: it started earlier than predicted)."""
        m = submitted_margin_s
        self._book(START, _late(m), zone)
        if ahead_id is not None and queue_s > 0:
            cause = queue_cause(ahead_id)
            self.delayed(cause, queue_s, zone)
            m -= queue_s
            self._book(cause, _late(m))
        if start_delay_s > 0:
            self.delayed(START, start_delay_s, zone)
        m -= start_delay_s
        self._book(START, _late(m))
        if self.shares.get(START) == 0.0 and START not in self.delays:
            del self.shares[START]

    def sample(self, margin_s: float) -> None:
        """A margin sample of the running mission."""
        self._book(self.current, _late(margin_s))

    def expect(self, cause: str | None, zone: str | None = None) -> None:
        """The traffic rules decided a wait for `cause` ahead (None: no wait decided now):
        the margin it lowers is booked to it, unless another cause is at work. A wait
        withdrawn before it began books what follows to `unknown` again."""
        if cause == self.expected:
            return
        if self.expected is not None and self.current == self.expected:
            self.current = UNKNOWN
        self.expected = None
        if cause is not None and self.current == UNKNOWN:
            self.expected = cause
            self.current = cause
            self.shares.setdefault(cause, 0.0)
            self.zones.setdefault(cause, zone)

    def begin(self, cause: str, zone: str | None) -> None:
        """The robot meets `cause` (an obstacle): what follows is booked to it."""
        self.expected = None
        self.current = cause
        self.shares.setdefault(cause, 0.0)
        self.zones.setdefault(cause, zone)

    def confirm(self, cause: str) -> None:
        """The unconfirmed wait (`UNCONFIRMED`) turned out a wait for `cause` (the robot
        waits on, now for a named robot, as one wait): what was booked to it so far is
        `cause`'s, and so is what follows while it lasts."""
        if UNCONFIRMED not in self.shares:
            return
        share = self.shares.pop(UNCONFIRMED)
        self.shares[cause] = self.shares.get(cause, 0.0) + share
        delay = self.delays.pop(UNCONFIRMED, 0.0)
        if delay:
            self.delays[cause] = self.delays.get(cause, 0.0) + delay
        zone = self.zones.pop(UNCONFIRMED, None)
        self.zones.setdefault(cause, zone)
        if self.current == UNCONFIRMED:
            self.current = cause

    def unconfirmed_ended(self, t_s: float) -> None:
        """The unconfirmed wait ended without naming a robot, at mission time `t_s`."""
        self.released = (t_s, self.shares.get(UNKNOWN, 0.0))

    def begun_after_release(self, cause: str, t_s: float, within_s: float) -> None:
        """A wait for `cause` began at mission time `t_s`: when the unconfirmed wait ended
        unnamed less than `within_s` before (its end was the order to wait for `cause`
        further on, which the margin showed at once), what was booked to `unknown` since
        is `cause`'s."""
        released, self.released = self.released, None
        if released is None or not 0.0 <= t_s - released[0] < within_s:
            return
        grown = self.shares.get(UNKNOWN, 0.0) - released[1]
        if grown > 0:
            self.shares[UNKNOWN] -= grown
            self.shares[cause] = self.shares.get(cause, 0.0) + grown

    def end(self, cause: str, delay_s: float) -> None:
        """The robot is past `cause`, which cost it `delay_s`."""
        self.delayed(cause, delay_s)
        if self.current == cause:
            self.current = UNKNOWN

    def leading(self) -> str:
        """The cause with the largest share so far, in words."""
        booked = {c: v for c, v in self.shares.items() if v > 0}
        cause = max(booked, key=lambda c: booked[c]) if booked else self.current
        return describe(cause)

    def final(self, lateness_s: float) -> tuple[CauseShare, ...]:
        """The shares of the final lateness (they sum to it), each cause once, the largest
        first."""
        self._book(self.current, max(0.0, lateness_s))
        total = self.lateness_s
        positive = {c: v for c, v in self.shares.items() if v > 0}
        scale = total / sum(positive.values()) if positive and total > 0 else 0.0
        out = []
        for cause, share in self.shares.items():
            delay = self.delays.get(cause, 0.0)
            part = share * scale if share > 0 else 0.0
            if part <= 1e-9 and delay == 0.0:
                continue  # booked and given back within the same cause: nothing to show
            out.append(CauseShare(cause, part, delay, self.zones.get(cause)))
        return tuple(sorted(out, key=lambda c: (-c.lateness_share_s, -c.delay_s)))
