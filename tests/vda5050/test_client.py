"""The service's MQTT connection: it comes back after the broker does, subscribed again, and
what was published while the broker was away goes out once it is back."""

from __future__ import annotations

import asyncio
import subprocess
import time
from pathlib import Path

import paho.mqtt.client as mqtt
import pytest

from service.vda5050.client import BrokerAddress, MqttLink
from tests.service.conftest import free_port
from tests.vda5050.conftest import MOSQUITTO, Broker, _stop, _wait_accepting, publish

BOUND_S = 30.0  # [s] only stops a broken test from hanging


def start_broker(tmp_path: Path, port: int) -> subprocess.Popen[bytes]:
    conf = tmp_path / f"mosquitto-{port}.conf"
    conf.write_text(f"listener {port} 127.0.0.1\nallow_anonymous true\n")
    proc = subprocess.Popen(
        [str(MOSQUITTO), "-c", str(conf)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    _wait_accepting("127.0.0.1", port, proc)
    return proc


async def until(what: str, probe: object) -> None:
    async def wait() -> None:
        while not probe():  # type: ignore[operator]
            await asyncio.sleep(0.02)

    try:
        await asyncio.wait_for(wait(), BOUND_S)
    except TimeoutError:
        pytest.fail(f"never: {what}")


def test_the_link_reconnects_resubscribes_and_sends_what_waited(tmp_path: Path) -> None:
    port = free_port()
    broker = Broker("127.0.0.1", port)
    got: list[tuple[str, bytes]] = []
    proc = start_broker(tmp_path, port)

    async def scenario() -> None:
        nonlocal proc
        link = MqttLink(
            BrokerAddress.parse(broker.url), "uagv", lambda t, p: got.append((t, p)), "t"
        )
        task = asyncio.create_task(link.run())
        try:
            await until("connected", lambda: link.connected)
            await asyncio.to_thread(publish, broker, [("uagv/v2/acme/a1/state", b"1")])
            await until("the first message", lambda: len(got) == 1)
            _stop(proc)
            await until("the link sees the broker gone", lambda: not link.connected)
            # while the broker is away (retained, so that a subscriber who comes later sees it)
            link.publish("uagv/v2/acme/a1/order", b"waited", retain=True)
            proc = start_broker(tmp_path, port)
            await until("connected again", lambda: link.connected and link.connects == 2)
            # subscribed again: a vehicle's message reaches it; and what waited went out
            sent: list[bytes] = []

            def listen() -> None:
                c = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2)
                c.on_message = lambda _c, _u, m: sent.append(m.payload)
                c.connect("127.0.0.1", port)
                c.subscribe("uagv/v2/acme/a1/order", 1)
                c.loop_start()
                try:
                    link.publish("uagv/v2/acme/a1/order", b"after")
                    for _ in range(500):
                        if b"after" in sent and b"waited" in sent:
                            break
                        time.sleep(0.02)
                finally:
                    c.loop_stop()
                    c.disconnect()

            await asyncio.to_thread(publish, broker, [("uagv/v2/acme/a1/state", b"2")])
            await until("the second message", lambda: len(got) == 2)
            await asyncio.to_thread(listen)
            assert b"waited" in sent and b"after" in sent
        finally:
            task.cancel()

    try:
        asyncio.run(scenario())
    finally:
        _stop(proc)
    assert got == [("uagv/v2/acme/a1/state", b"1"), ("uagv/v2/acme/a1/state", b"2")]


@pytest.mark.parametrize(
    ("url", "words"),
    [
        ("http://h:1883", "must start with mqtt://"),
        ("mqtt://", "must name a host"),
        ("mqtt://h:1883/path", "must name a host"),
        ("mqtt://u:p@h:1883", "must name a host"),
        ("mqtt://h:99999", "port"),
    ],
)
def test_a_bad_broker_url_is_refused_with_what_to_fix(url: str, words: str) -> None:
    with pytest.raises(ValueError, match=words):
        BrokerAddress.parse(url)


def test_a_broker_url_without_a_port_takes_the_standard_one() -> None:
    assert BrokerAddress.parse("mqtt://broker.fab") == BrokerAddress("broker.fab", 1883)
