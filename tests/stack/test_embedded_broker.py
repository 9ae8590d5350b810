"""The embedded broker (amqtt, MQTT 3.1.1) that `greentwin up` falls back to."""

from __future__ import annotations

import asyncio
from collections.abc import Iterator, Mapping

import pytest

from shared.embedded_broker import EmbeddedBroker, amqtt_available
from shared.mqtt import Bus, hold
from shared.schemas import GloveSample, HandAngles, Message, TwinMode, now_ns
from shared.settings import BusSettings
from shared.topics import GLOVE_SAMPLE, TWIN_MODE

pytestmark = [
    pytest.mark.integration,
    pytest.mark.skipif(not amqtt_available(), reason="amqtt is not installed"),
]


@pytest.fixture
def embedded() -> Iterator[EmbeddedBroker]:
    broker = EmbeddedBroker()
    broker.start()
    yield broker
    broker.stop()


async def test_typed_round_trip_retained_and_bad_input(embedded: EmbeddedBroker, site: str) -> None:
    settings = BusSettings(port=embedded.port, site=site, protocol="3.1.1", backoff_cap_s=0.5)
    got: list[Message] = []

    async def inbox(msg: Message, params: Mapping[str, str]) -> None:
        got.append(msg)

    pub = Bus("pub", settings, client_id=f"pub-{site}")
    sub = Bus("sub", settings, client_id=f"sub-{site}")
    sub.subscribe(GLOVE_SAMPLE, inbox, observe=True)
    sub.subscribe(TWIN_MODE, inbox)
    tasks = [asyncio.create_task(hold(pub))]
    try:
        await pub.wait_connected()
        assert pub.socket_nodelay()
        mode = TwinMode(mode="Digital2Digital", version=3, t_ns=now_ns(), by="test")
        await pub.publish(TWIN_MODE, mode)  # retained: a later subscriber still gets it
        tasks.append(asyncio.create_task(hold(sub)))
        await sub.wait_connected()
        hand = HandAngles(thumb=1, index=2, middle=3, ring=4, little=5, palm_x=0, palm_y=0)
        for seq in range(3):
            await pub.publish_raw(GLOVE_SAMPLE, b"{broken", glove="g1")
            await pub.publish(
                GLOVE_SAMPLE,
                GloveSample(
                    glove="g1", seq=seq, t_sense_ns=now_ns(), hand=hand, source="synthetic"
                ),
                glove="g1",
            )
        async with asyncio.timeout(5):
            while len(got) < 4:
                await asyncio.sleep(0.02)
        assert got[0] == mode
        assert [m.seq for m in got[1:] if isinstance(m, GloveSample)] == [0, 1, 2]
    finally:
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
