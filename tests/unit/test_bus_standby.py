"""The Bus's hot standby without a broker: when there is one, where it goes, what is dropped
as a copy of what the lost session handled."""

from __future__ import annotations

import time

import aiomqtt

from shared.mqtt import Bus
from shared.settings import BusSettings

THREE = ["127.0.0.1:1", "127.0.0.1:2", "127.0.0.1:3"]


def msg(topic: str, payload: bytes) -> aiomqtt.Message:
    return aiomqtt.Message(topic, payload, qos=0, retain=False, mid=0, properties=None)


def test_a_standby_only_with_several_brokers_unless_turned_off() -> None:
    assert not BusSettings().standby_on()
    assert not BusSettings(standby=True).standby_on()  # one broker: nothing to stand by on
    assert BusSettings(brokers=THREE).standby_on()
    assert not BusSettings(brokers=THREE, standby=False).standby_on()


def test_the_standby_goes_where_neither_the_main_nor_the_data_session_is() -> None:
    bus = Bus("t", BusSettings(brokers=THREE))
    assert bus.broker == ("127.0.0.1", 1)
    # The data session starts on the next broker, the standby on the one after it.
    assert bus._standby_address(0) == ("127.0.0.1", 3)
    assert bus._standby_address(1) == ("127.0.0.1", 2)  # retrying: the other one
    bus._at = 2  # the main session failed over to the third
    assert {bus._standby_address(0), bus._standby_address(1)} == {
        ("127.0.0.1", 1),
        ("127.0.0.1", 2),
    }


def test_after_a_promotion_a_copy_of_what_was_handled_is_dropped_once() -> None:
    bus = Bus("t", BusSettings(brokers=THREE))
    estop = msg("greentwin/gh1/arm/arm1/estop", b'{"engaged": true, "t_ns": 1}')
    other = msg("greentwin/gh1/arm/arm1/estop", b'{"engaged": true, "t_ns": 2}')
    assert not bus._handled_before(str(estop.topic), estop)  # the main session's
    # No promotion yet: the same bytes again are a new message (republished state).
    assert not bus._handled_before(str(estop.topic), estop)
    bus._dedupe_until = time.monotonic() + 2.0  # what a promotion sets
    assert bus._handled_before(str(estop.topic), estop)  # the standby's copy
    assert not bus._handled_before(str(other.topic), other)  # not handled before: it is new
    bus._dedupe_until = 0.0
    assert not bus._handled_before(str(estop.topic), estop)
