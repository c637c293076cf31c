"""Settings: built by a function, from arguments and an injected environment."""

from __future__ import annotations

import math

import pytest

from service.settings import SettingsError, build_settings, is_loopback


def test_defaults_bind_loopback_without_a_token() -> None:
    s = build_settings(environ={})
    assert s.host == "127.0.0.1" and s.token is None and s.port == 8000


def test_a_public_host_without_a_token_is_refused() -> None:
    with pytest.raises(SettingsError, match="ONTIME_TOKEN"):
        build_settings(host="0.0.0.0", environ={})


def test_a_public_host_with_a_token_is_accepted_and_the_token_not_shown() -> None:
    s = build_settings(host="0.0.0.0", environ={"ONTIME_TOKEN": "s3cret"})
    assert s.token == "s3cret"
    assert "s3cret" not in repr(s)


@pytest.mark.parametrize("host", ["127.0.0.1", "::1", "localhost", "127.1.2.3"])
def test_loopback_hosts(host: str) -> None:
    assert is_loopback(host)


@pytest.mark.parametrize("host", ["0.0.0.0", "10.0.0.1", "::", "example.com"])
def test_other_hosts(host: str) -> None:
    assert not is_loopback(host)


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"speed": 0}, "--speed"),
        ({"telemetry_hz": -1}, "--telemetry-hz"),
        ({"port": 70000}, "--port"),
        ({"batch_min_robots": -1}, "--batch-min-robots must be from 0"),
    ],
)
def test_bad_options_name_the_flag(kw: dict[str, float], message: str) -> None:
    with pytest.raises(SettingsError, match=message):
        build_settings(environ={}, **kw)  # type: ignore[arg-type]


def test_history_days_default_to_thirty_and_must_be_positive() -> None:
    assert build_settings(environ={}).history_days == 30.0
    assert build_settings(history_days=7, environ={}).history_days == 7
    with pytest.raises(SettingsError, match="--history-days"):
        build_settings(history_days=0, environ={})


@pytest.mark.parametrize("days", [0.5 / 24, 1e-6, 0.0, -1.0])
def test_history_days_below_an_hour_are_refused_in_one_sentence(days: float) -> None:
    with pytest.raises(SettingsError) as refused:
        build_settings(history_days=days, environ={})
    message = str(refused.value)
    assert message.startswith("--history-days must be from") and "an hour" in message
    assert message.endswith(".") and message.count(". ") == 0
    assert build_settings(history_days=1 / 24, environ={}).history_days == 1 / 24


@pytest.mark.parametrize(
    ("option", "value"),
    [("history_full_hours", 0.5), ("history_full_hours", math.nan),
     ("history_keep_every_s", 0.0), ("history_keep_every_s", 7200.0),
     ("history_keep_every_s", math.inf), ("history_detail_days", 0.01),
     ("history_detail_days", math.nan), ("history_detail_days", 1e6)],
)  # fmt: skip
def test_the_decimation_options_out_of_range_are_refused(option: str, value: float) -> None:
    with pytest.raises(SettingsError, match=f"--{option.replace('_', '-')} must be from"):
        build_settings(**{option: value}, environ={})  # type: ignore[arg-type]
    s = build_settings(environ={})
    assert (s.history_full_hours, s.history_keep_every_s) == (1.0, 60.0)
    assert s.history_detail_days == 2.0


def test_a_worker_steps_its_robots_in_batches_of_eight_or_more_unless_told_not_to() -> None:
    assert build_settings(environ={}).batch_min_robots == 8
    assert build_settings(environ={}, batch_min_robots=0).batch_min_robots == 0
