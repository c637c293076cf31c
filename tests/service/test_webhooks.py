"""The alert webhooks: URLs checked at start, a secret required, the file; the signature a
receiver checks; the back-off of the retries."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cli import main as cli
from service.settings import SettingsError, build_settings
from service.webhooks.config import DeliveryPolicy
from service.webhooks.sender import backoff_s
from service.webhooks.signing import (
    ATTEMPT_HEADER,
    DELIVERY_HEADER,
    SIGNATURE_HEADER,
    TIMESTAMP_HEADER,
    delivery_body,
    delivery_headers,
    signature,
    verify,
)

SECRET = "s3cret-0123456789abcdef"
ENV = {"ONTIME_ALERT_WEBHOOK_SECRET": SECRET}


def test_webhooks_in_the_order_given_each_once_with_the_secret_of_the_environment() -> None:
    s = build_settings(
        alert_webhooks=[
            "https://mes.fab.example/ontime/alerts",
            "http://127.0.0.1:9000/hook",
            "https://mes.fab.example/ontime/alerts",
        ],
        environ=ENV,
    )
    assert [(w.index, w.host, w.secret) for w in s.alert_webhooks] == [
        (0, "mes.fab.example", SECRET),
        (1, "127.0.0.1:9000", SECRET),
    ]
    assert s.webhook_policy == DeliveryPolicy()
    assert build_settings(environ=ENV).alert_webhooks == ()


def test_neither_the_secret_nor_the_url_is_shown() -> None:
    url = "https://hooks.fab.example/services/T0/B0/tok3n"
    s = build_settings(alert_webhooks=[url], alert_webhook_secret=SECRET, environ={})
    (hook,) = s.alert_webhooks
    assert hook.secret == SECRET  # the flag, when the environment has none
    assert SECRET not in repr(s) and "tok3n" not in repr(s)
    assert hook.shown == "https://hooks.fab.example/…" and "tok3n" not in hook.key


@pytest.mark.parametrize(
    ("url", "said"),
    [
        ("ftp://mes.fab.example/x", "only http:// and https://"),
        ("mes.fab.example/hook", "only http:// and https://"),
        ("https:///hook", "names no host"),
        ("https://mes.fab.example:99999/hook", "cannot be read"),
        ("https://mes.fab.example/hook#here", "#fragment"),
        ("https://mes.fab.example/my hook", "spaces"),
    ],
)
def test_a_url_that_is_no_webhook_is_refused_naming_the_flag(url: str, said: str) -> None:
    with pytest.raises(SettingsError, match="--alert-webhook") as refused:
        build_settings(alert_webhooks=[url], environ=ENV)
    assert said in str(refused.value)


def test_a_webhook_without_a_secret_is_refused() -> None:
    with pytest.raises(SettingsError, match="ONTIME_ALERT_WEBHOOK_SECRET"):
        build_settings(alert_webhooks=["https://mes.fab.example/hook"], environ={})
    with pytest.raises(SettingsError, match="at least 16"):
        build_settings(
            alert_webhooks=["https://mes.fab.example/hook"],
            environ={"ONTIME_ALERT_WEBHOOK_SECRET": "short"},
        )


def test_the_file_lists_webhooks_with_their_own_secrets_and_the_timing(tmp_path: Path) -> None:
    path = tmp_path / "webhooks.yaml"
    path.write_text(
        "secret: file-secret-0123456789\n"
        "webhooks:\n"
        "  - https://mes.fab.example/ontime/alerts\n"
        "  - url: https://ops.fab.example:8443/hook\n"
        "    secret: ops-secret-0123456789\n"
        "timeout_s: 5\n"
        "retry_initial_s: 0.5\n"
        "retry_max_s: 30\n"
    )
    s = build_settings(
        alert_webhooks=["http://localhost:9000/hook"], alert_webhook_config=path, environ={}
    )
    assert [(w.index, w.host, w.secret) for w in s.alert_webhooks] == [
        (0, "localhost:9000", "file-secret-0123456789"),  # the flags' first, the file's secret
        (1, "mes.fab.example", "file-secret-0123456789"),
        (2, "ops.fab.example:8443", "ops-secret-0123456789"),
    ]
    assert s.webhook_policy == DeliveryPolicy(timeout_s=5, retry_initial_s=0.5, retry_max_s=30)
    # the environment's secret comes before the file's, a webhook's own before both
    env = build_settings(alert_webhook_config=path, environ=ENV).alert_webhooks
    assert [w.secret for w in env] == [SECRET, "ops-secret-0123456789"]


@pytest.mark.parametrize(
    ("text", "said"),
    [
        ("webhooks: [https://mes.fab.example/x]\nretries: 3\n", "retries: Extra inputs"),
        ("- https://mes.fab.example/x\n", "must hold a mapping"),
        ("webhooks: [ftp://mes.fab.example/x]\n", "only http:// and https://"),
        ("webhooks: [https://mes.fab.example/x]\ntimeout_s: 0\n", "timeout_s must be in"),
        (
            "webhooks: [https://mes.fab.example/x]\nretry_initial_s: 9\nretry_max_s: 3\n",
            "must not be below retry_initial_s",
        ),
        ("webhooks: {url: [\n", "not YAML or JSON"),
    ],
)
def test_a_bad_file_is_refused_naming_the_file_and_what_is_wrong(
    tmp_path: Path, text: str, said: str
) -> None:
    path = tmp_path / "webhooks.yaml"
    path.write_text(text)
    with pytest.raises(SettingsError, match="--alert-webhook-config") as refused:
        build_settings(alert_webhook_config=path, environ=ENV)
    assert said in str(refused.value)
    with pytest.raises(SettingsError, match="cannot be read"):
        build_settings(alert_webhook_config=tmp_path / "absent.yaml", environ=ENV)


def test_serve_refuses_a_bad_webhook_in_one_sentence(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("ONTIME_ALERT_WEBHOOK_SECRET", raising=False)
    db = str(tmp_path / "ontime.db")
    hook = "https://mes.fab.example/hook"
    assert cli.main(["serve", "--db", db, "--alert-webhook", "ftp://mes.fab.example/x"]) == 2
    assert "ontime serve: --alert-webhook 'ftp://mes.fab.example/x'" in capsys.readouterr().err
    assert cli.main(["serve", "--db", db, "--alert-webhook", hook]) == 2
    assert "has no secret" in capsys.readouterr().err
    assert not (tmp_path / "ontime.db").exists()  # refused before anything started


def test_the_signature_is_the_hmac_sha256_of_the_body_in_hex() -> None:
    # the HMAC-SHA256 example every implementation is checked against (RFC 4231 style)
    body = b"The quick brown fox jumps over the lazy dog"
    expected = "sha256=f7bc83f430538424b13298e6aa6fb143ef4d59a14946175997479dbc2d1a3cd8"
    assert signature("key", body) == expected
    assert verify("key", body, expected)
    assert not verify("key", body + b" ", expected)
    assert not verify("another key", body, expected)
    assert not verify("key", body, None)


def test_a_delivery_is_signed_over_the_very_bytes_sent() -> None:
    alert = {"id": 7, "type": "mission_completed", "robot_id": "amr-1", "margin_s": float("nan")}
    body = delivery_body("d-1", 2, 1_750_000_000, alert)
    headers = delivery_headers(SECRET, body, "d-1", 2, 1_750_000_000)
    assert json.loads(body) == {
        "delivery_id": "d-1",
        "attempt": 2,
        "sent_at": "2025-06-15T15:06:40.000Z",
        "alert": {**alert, "margin_s": None},  # JSON has no NaN
    }
    assert headers[DELIVERY_HEADER] == "d-1" and headers[ATTEMPT_HEADER] == "2"
    assert headers[TIMESTAMP_HEADER] == "1750000000"
    assert headers["Content-Type"] == "application/json"
    assert verify(SECRET, body, headers[SIGNATURE_HEADER])


def test_the_back_off_doubles_up_to_its_cap_with_a_random_half() -> None:
    policy = DeliveryPolicy(timeout_s=10.0, retry_initial_s=1.0, retry_max_s=60.0)
    longest = [backoff_s(n, policy, jitter=1.0 - 1e-12) for n in range(1, 10)]
    assert longest == pytest.approx([1, 2, 4, 8, 16, 32, 60, 60, 60])
    assert backoff_s(3, policy, jitter=0.0) == pytest.approx(2.0)  # half of 4 s at least
    assert backoff_s(10_000, policy, jitter=0.5) == pytest.approx(45.0)  # no overflow
