"""A delivery's lifecycle (one alert to one webhook): its states and transitions, written once."""

from __future__ import annotations

import enum


class DeliveryState(enum.StrEnum):
    PENDING = "pending"  # not delivered yet: it is sent, or waits for its turn or its retry
    DELIVERED = "delivered"  # the receiver answered 2xx
    GIVEN_UP = "given_up"  # not delivered within the history's retention, or its webhook
    # is no longer configured

    @property
    def ended(self) -> bool:
        return not ALLOWED[self]


# A failed attempt leaves a delivery pending; delivered and given up are ends. A late
# answer about a delivery that has ended changes nothing.
ALLOWED: dict[DeliveryState, frozenset[DeliveryState]] = {
    DeliveryState.PENDING: frozenset(
        {DeliveryState.PENDING, DeliveryState.DELIVERED, DeliveryState.GIVEN_UP}
    ),
    DeliveryState.DELIVERED: frozenset(),
    DeliveryState.GIVEN_UP: frozenset(),
}


class TransitionError(RuntimeError):
    """A state change the lifecycle does not allow: a bug in the caller, never bad input."""


def check_transition(old: DeliveryState, new: DeliveryState) -> None:
    if new not in ALLOWED[old]:
        raise TransitionError(f"A delivery cannot go from {old} to {new}.")
