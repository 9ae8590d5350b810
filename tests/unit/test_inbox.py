"""The Inbox: safety before control before data, latest-wins per data topic, every bound."""

from __future__ import annotations

import asyncio

import aiomqtt
import pytest

from shared.inbox import Inbox, Lane


def msg(topic: str, payload: bytes = b"{}") -> aiomqtt.Message:
    return aiomqtt.Message(topic, payload, qos=0, retain=False, mid=0, properties=None)


def route(topic: str) -> Lane | None:
    if topic.endswith("/estop"):
        return "safety"
    if topic.endswith("/status"):
        return "control"
    if topic.endswith("/probe"):
        return "stream"
    if topic.endswith("/sample"):
        return "data"
    return None


def make(
    control_max: int = 8, topics_max: int = 8, stream_max: int = 8
) -> tuple[Inbox, list[tuple[str, str]]]:
    drops: list[tuple[str, str]] = []
    inbox = Inbox(
        route,
        control_max=control_max,
        data_topics_max=topics_max,
        stream_max=stream_max,
        on_drop=lambda t, r: drops.append((t, r)),
    )
    return inbox, drops


async def test_an_estop_comes_out_before_a_flood_of_samples_and_status() -> None:
    inbox, _ = make()
    for i in range(1000):
        inbox.put_nowait(msg("g/g1/sample", str(i).encode()))
    inbox.put_nowait(msg("s/status"))
    inbox.put_nowait(msg("a/arm1/estop"))
    first = await asyncio.wait_for(inbox.get(), 1)
    second = await asyncio.wait_for(inbox.get(), 1)
    assert [str(first.topic), str(second.topic)] == ["a/arm1/estop", "s/status"]


async def test_data_keeps_only_the_newest_per_topic_round_robin() -> None:
    inbox, drops = make()
    for i in range(5000):
        inbox.put_nowait(msg("g/g1/sample", str(i).encode()))
    inbox.put_nowait(msg("g/g2/sample", b"only"))
    got = [await asyncio.wait_for(inbox.get_data(), 1) for _ in range(2)]
    assert [(str(m.topic), m.payload) for m in got] == [
        ("g/g1/sample", b"4999"),
        ("g/g2/sample", b"only"),
    ]
    assert drops.count(("g/g1/sample", "superseded")) == 4999
    assert inbox.qsize() == 0


async def test_every_lane_is_bounded_and_counts_what_it_drops() -> None:
    inbox, drops = make(control_max=3, topics_max=2, stream_max=2)
    for i in range(5):
        inbox.put_nowait(msg("s/status", str(i).encode()))
    for g in ("g1", "g2", "g3"):
        inbox.put_nowait(msg(f"g/{g}/sample"))
    for i in range(4):
        inbox.put_nowait(msg("x/probe", str(i).encode()))
    inbox.put_nowait(msg("nobody/subscribed"))
    assert inbox.depth() == {"safety": 0, "control": 3, "stream": 2, "data": 2}
    assert [(await inbox.get()).payload for _ in range(3)] == [b"2", b"3", b"4"]
    assert ("g/g3/sample", "too_many_topics") in drops
    assert drops.count(("s/status", "queue_full")) == 2
    assert drops.count(("x/probe", "queue_full")) == 2
    assert ("nobody/subscribed", "unrouted") in drops


async def test_stream_and_data_take_turns_so_neither_starves() -> None:
    inbox, _ = make(stream_max=100)
    for i in range(50):
        inbox.put_nowait(msg("x/probe", str(i).encode()))
    inbox.put_nowait(msg("g/g1/sample"))
    got = [str((await inbox.get_data()).topic) for _ in range(3)]
    assert "g/g1/sample" in got


async def test_get_waits_until_something_arrives() -> None:
    inbox, _ = make()
    waiter = asyncio.create_task(inbox.get())
    data = asyncio.create_task(inbox.get_data())
    await asyncio.sleep(0.01)
    assert not waiter.done() and not data.done()
    inbox.put_nowait(msg("g/g1/sample"))
    inbox.put_nowait(msg("a/arm1/estop"))
    assert str((await asyncio.wait_for(waiter, 1)).topic) == "a/arm1/estop"
    assert str((await asyncio.wait_for(data, 1)).topic) == "g/g1/sample"


def test_bounds_must_be_positive() -> None:
    with pytest.raises(ValueError):
        make(control_max=0)


def make_standby(keep_s: float = 2.0) -> tuple[Inbox, list[tuple[str, str]]]:
    drops: list[tuple[str, str]] = []
    inbox = Inbox(
        route,
        control_max=4,
        data_topics_max=8,
        stream_max=8,
        on_drop=lambda t, r: drops.append((t, r)),
        standby=True,
        keep_s=keep_s,
    )
    return inbox, drops


async def test_a_standby_discards_data_and_keeps_its_last_safety_and_control() -> None:
    inbox, drops = make_standby()
    inbox.put_nowait(msg("g/g1/sample"))
    inbox.put_nowait(msg("p/probe"))
    for i in range(6):  # bounded: the oldest two go
        inbox.put_nowait(msg("a/arm1/estop", str(i).encode()))
    assert inbox.standby and inbox.empty()  # nothing is served while it holds
    assert drops == [("g/g1/sample", "standby_copy"), ("p/probe", "standby_copy")]
    assert inbox.promote() == 4
    assert not inbox.standby
    got = [await asyncio.wait_for(inbox.get(), 1) for _ in range(4)]
    assert [m.payload for m in got] == [b"2", b"3", b"4", b"5"]
    inbox.put_nowait(msg("g/g1/sample", b"now"))  # promoted: an inbox like any other
    assert (await asyncio.wait_for(inbox.get_data(), 1)).payload == b"now"


async def test_a_standby_replays_only_what_it_received_in_the_last_keep_s() -> None:
    inbox, _ = make_standby(keep_s=0.2)
    inbox.put_nowait(msg("s/status", b"old"))
    await asyncio.sleep(0.3)
    inbox.put_nowait(msg("a/arm1/estop", b"new"))
    assert inbox.promote() == 1
    assert (await asyncio.wait_for(inbox.get(), 1)).payload == b"new"
    assert inbox.empty()
