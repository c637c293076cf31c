"""The alert webhooks' settings: each receiver's URL and secret, and how deliveries are retried.

From `--alert-webhook URL` (repeatable), `--alert-webhook-secret` or the environment's
`ONTIME_ALERT_WEBHOOK_SECRET`, and an optional file (`--alert-webhook-config`, YAML or JSON)
that may list more webhooks, each with its own secret, and the delivery's timing.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated
from urllib.parse import urlsplit

import httpx
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from service.hosts import is_loopback_name

SECRET_ENV = "ONTIME_ALERT_WEBHOOK_SECRET"
MIN_SECRET_CHARS = 16  # a shorter secret could be guessed offline from one signed delivery
MAX_WEBHOOKS = 16
TIMEOUT_S = 10.0  # [s] wall: an attempt without a full answer by then fails
RETRY_INITIAL_S = 1.0  # [s] wall: the wait after a first failed attempt
RETRY_MAX_S = 60.0  # [s] wall: the longest wait between two attempts


class WebhookConfigError(ValueError):
    """Webhook settings the service refuses to start with; the message says what to change."""


@dataclass(frozen=True, slots=True)
class DeliveryPolicy:
    """How long one attempt may take and how the retries of a delivery are spaced."""

    timeout_s: float = TIMEOUT_S  # [s] wall: an attempt without a full answer by then fails
    retry_initial_s: float = RETRY_INITIAL_S  # [s] wall: the wait after a first failure...
    retry_max_s: float = RETRY_MAX_S  # [s] ...doubled after each further one, up to this

    def check(self) -> DeliveryPolicy:
        """This policy, or a WebhookConfigError naming the bad field."""
        for name, value, top in (
            ("timeout_s", self.timeout_s, 300.0),
            ("retry_initial_s", self.retry_initial_s, 3600.0),
            ("retry_max_s", self.retry_max_s, 86400.0),
        ):
            if not (math.isfinite(value) and 0.0 < value <= top):
                raise WebhookConfigError(f"{name} must be in (0, {top:g}] s, got {value}.")
        if self.retry_max_s < self.retry_initial_s:
            raise WebhookConfigError(
                f"retry_max_s ({self.retry_max_s:g} s) must not be below retry_initial_s "
                f"({self.retry_initial_s:g} s)."
            )
        return self


@dataclass(frozen=True, slots=True)
class Webhook:
    """One receiver of the alerts: where they are POSTed and the secret that signs them."""

    index: int  # from 0, in the order given: the `webhook` label of the metrics and the API
    url: str = field(repr=False)  # its path or query may carry a credential: never shown
    secret: str = field(repr=False)

    @property
    def key(self) -> str:
        """The webhook's name in the history: a digest of its URL (never the URL, which may
        carry a credential), the same across restarts while the URL stays the same."""
        return webhook_key(self.url)

    @property
    def host(self) -> str:
        """Its host and explicit port, as the metrics and GET /alerts show it."""
        return url_host(self.url)

    @property
    def shown(self) -> str:
        """The URL as the logs show it (`shown_url`)."""
        return shown_url(self.url)


def shown_url(url: str) -> str:
    """A webhook's URL as a log or a message shows it: its scheme and host, the rest elided."""
    return f"{urlsplit(url).scheme}://{url_host(url)}/…"


def webhook_key(url: str) -> str:
    return hashlib.sha256(url.encode()).hexdigest()[:16]


def url_host(url: str) -> str:
    parts = urlsplit(url)
    host = parts.hostname or ""
    if ":" in host:
        host = f"[{host}]"
    return host if parts.port is None else f"{host}:{parts.port}"


def sends_in_clear(url: str) -> bool:
    """Whether alerts to `url` cross the network unencrypted (http to another machine)."""
    parts = urlsplit(url)
    return parts.scheme == "http" and not is_loopback_name(parts.hostname or "")


def check_url(url: str, where: str) -> str:
    """`url` if it is an http or https URL with a host; a WebhookConfigError naming
    `where` (the flag or the file it came from) otherwise."""
    problem = _url_problem(url)
    if problem is not None:
        raise WebhookConfigError(
            f"{where} {url!r} is not a webhook URL: {problem}; give one such as "
            "https://mes.fab.example/ontime/alerts."
        )
    return url


def _url_problem(url: str) -> str | None:
    if url != url.strip() or any(c.isspace() for c in url):
        return "it has spaces in it"
    try:
        parts = urlsplit(url)
        port = parts.port  # a port that is not a number, or out of range, raises here
        httpx.URL(url)
    except (ValueError, httpx.InvalidURL) as exc:
        return f"it cannot be read ({exc})"
    if parts.scheme.lower() not in ("http", "https"):
        return "only http:// and https:// are sent to"
    if not parts.hostname:
        return "it names no host"
    if port == 0:
        return "port 0 is no port to send to"
    if parts.fragment:
        return "it has a #fragment, which is never sent"
    return None


Url = Annotated[str, Field(min_length=1, max_length=2048)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class WebhookEntry(_Strict):
    url: Url
    secret: str | None = Field(None, description="this receiver's own secret")


class WebhookFile(_Strict):
    """The file of `--alert-webhook-config`: a mapping, in YAML or JSON."""

    secret: str | None = Field(None, description="the webhooks' secret, unless one has its own")
    webhooks: list[Url | WebhookEntry] = Field(default_factory=list, max_length=MAX_WEBHOOKS)
    timeout_s: float = TIMEOUT_S
    retry_initial_s: float = RETRY_INITIAL_S
    retry_max_s: float = RETRY_MAX_S


def read_file(path: Path) -> WebhookFile:
    """The webhook file at `path`, or a WebhookConfigError that names the file and what in it
    is wrong."""
    where = f"--alert-webhook-config {path}"
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise WebhookConfigError(f"{where} cannot be read ({exc}).") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise WebhookConfigError(f"{where} is not YAML or JSON ({exc}).") from None
    if not isinstance(data, dict):
        raise WebhookConfigError(
            f"{where} must hold a mapping with a `webhooks` list, such as "
            "{webhooks: [https://mes.fab.example/ontime/alerts]}."
        )
    try:
        return WebhookFile.model_validate(data)
    except ValidationError as exc:
        first = exc.errors()[0]
        at = ".".join(str(p) for p in first["loc"]) or "the file"
        raise WebhookConfigError(f"{where}: {at}: {first['msg']}.") from None


def build_webhooks(
    urls: Sequence[str],
    secret: str | None,
    config_file: Path | None,
    environ: Mapping[str, str],
) -> tuple[tuple[Webhook, ...], DeliveryPolicy]:
    """The webhooks, numbered from 0: the `--alert-webhook` URLs, then the file's, each URL
    once. The secret of each: its own in the file, else `secret` (the flag), else the
    environment's ONTIME_ALERT_WEBHOOK_SECRET, else the file's `secret`. A webhook without a
    secret is refused: an unsigned alert cannot be told from a forgery."""
    read = read_file(config_file) if config_file is not None else WebhookFile.model_validate({})
    default = secret or environ.get(SECRET_ENV) or read.secret or None
    given: list[tuple[str, str | None, str]] = [(u, None, "--alert-webhook") for u in urls]
    for entry in read.webhooks:
        url, own = (entry, None) if isinstance(entry, str) else (entry.url, entry.secret)
        given.append((url, own, f"--alert-webhook-config {config_file}: webhook"))
    hooks: list[Webhook] = []
    seen: set[str] = set()
    for url, own, where in given:
        check_url(url, where)
        if url in seen:
            continue
        seen.add(url)
        signing = own or default
        if not signing:
            raise WebhookConfigError(
                f"The alert webhook {shown_url(url)} has no secret to sign its "
                f"deliveries with: set {SECRET_ENV} in the environment (or give "
                "--alert-webhook-secret, or `secret` in the --alert-webhook-config file)."
            )
        if len(signing) < MIN_SECRET_CHARS:
            raise WebhookConfigError(
                f"The secret of the alert webhook {shown_url(url)} has "
                f"{len(signing)} characters: give one of at least {MIN_SECRET_CHARS} (such as the "
                "output of `openssl rand -hex 32`)."
            )
        hooks.append(Webhook(len(hooks), url, signing))
    if len(hooks) > MAX_WEBHOOKS:
        raise WebhookConfigError(
            f"{len(hooks)} alert webhooks are given: at most {MAX_WEBHOOKS} are served."
        )
    try:
        policy = DeliveryPolicy(read.timeout_s, read.retry_initial_s, read.retry_max_s).check()
    except WebhookConfigError as exc:  # only the file sets them
        raise WebhookConfigError(f"--alert-webhook-config {config_file}: {exc}") from None
    return tuple(hooks), policy
