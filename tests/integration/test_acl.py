"""The generated ACL through the real Mosquitto: each user may publish what the topic
catalogue gives it and nothing else."""

from __future__ import annotations

import threading

import paho.mqtt.client as mqtt
import pytest
from paho.mqtt.enums import CallbackAPIVersion

from services.stack.broker import MosquittoBroker
from shared.topics import CATALOGUE, ROOT, TopicSpec
from shared.users import READ_WRITE_ALL, SERVICE_USERS

pytestmark = pytest.mark.integration
GLOVE_USER = ("g1", "g1-pass")  # the session broker's extra user (tests/conftest.py)


def may_publish(user: str, spec: TopicSpec[object], params: dict[str, str]) -> bool:
    """What the catalogue says."""
    if user in READ_WRITE_ALL or user in spec.publishers:
        return True
    return spec.own_write is not None and params[spec.own_write] == user


def topics_for(user: str, site: str) -> list[tuple[str, TopicSpec[object] | None, dict[str, str]]]:
    """Every catalogue topic with made-up ids, and with the user's own name where the
    catalogue lets a user publish under it; plus one topic outside the catalogue."""
    out: list[tuple[str, TopicSpec[object] | None, dict[str, str]]] = []
    for spec in CATALOGUE:
        variants = [{p: "x1" for p in spec.params}]
        if spec.own_write:
            variants.append({**variants[0], spec.own_write: user})
        for params in variants:
            out.append((spec.topic(site, **params), spec, params))  # type: ignore[arg-type]
    out.append((f"{ROOT}/{site}/elsewhere/x", None, {}))
    return out


def published(broker: MosquittoBroker, user: str, password: str, topics: list[str]) -> list[bool]:
    """Publish each topic at QoS 1 and read the broker's verdict from its PUBACK."""
    verdicts: dict[int, bool] = {}
    done = threading.Event()
    client = mqtt.Client(CallbackAPIVersion.VERSION2, client_id=f"acl-{user}", protocol=mqtt.MQTTv5)
    client.username_pw_set(user, password)

    def on_publish(c: object, u: object, mid: int, reason: object, props: object) -> None:
        verdicts[mid] = not getattr(reason, "is_failure", False)
        if len(verdicts) == len(topics):
            done.set()

    client.on_publish = on_publish
    client.connect(broker.host, broker.port)
    client.loop_start()
    try:
        mids = [client.publish(t, b"{}", qos=1).mid for t in topics]
        assert done.wait(10), f"{user}: {len(verdicts)} of {len(topics)} answered"
    finally:
        client.disconnect()
        client.loop_stop()
    return [verdicts[m] for m in mids]


@pytest.mark.parametrize("user", SERVICE_USERS)
def test_each_user_publishes_what_the_catalogue_gives_it_and_nothing_else(
    mosquitto: MosquittoBroker, site: str, user: str
) -> None:
    rows = topics_for(user, site)
    got = published(mosquitto, user, mosquitto.passwords[user], [t for t, _, _ in rows])
    wrong = [
        (topic, ok)
        for (topic, spec, params), ok in zip(rows, got, strict=True)
        if ok != (user in READ_WRITE_ALL if spec is None else may_publish(user, spec, params))
    ]
    assert not wrong, f"{user}: (topic, broker allowed) against the catalogue: {wrong}"


def test_a_glove_user_publishes_only_under_its_own_name(
    mosquitto: MosquittoBroker, site: str
) -> None:
    user, password = GLOVE_USER
    rows = topics_for(user, site)
    got = published(mosquitto, user, password, [t for t, _, _ in rows])
    allowed = {t for (t, _, _), ok in zip(rows, got, strict=True) if ok}
    assert allowed == {
        f"{ROOT}/{site}/glove/g1/sample",
        f"{ROOT}/{site}/glove/g1/online",  # a glove announces itself to predictor shards
        f"{ROOT}/{site}/status/g1/x1",
        f"{ROOT}/{site}/greenhouse/g1/telemetry",
    }
