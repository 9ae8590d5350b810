"""A real recording replayed by glove_ingest (its own process) moves the servo model within
the arm's limits, end to end through the broker."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys

import pytest

from services.arm_commander.config import DEFAULT
from services.arm_commander.settings import ArmSettings
from services.stack.broker import MosquittoBroker
from shared.schemas import ARM_JOINTS, ArmJoints
from shared.topics import TWIN_MODE
from tests.arm.conftest import FIXTURES, StartArm
from tests.arm.test_service import mode, watch
from tests.conftest import BusFactory

pytestmark = pytest.mark.integration


def inside(j: ArmJoints) -> bool:
    return all(
        DEFAULT.limits(n).lo - 1e-9 <= v <= DEFAULT.limits(n).hi + 1e-9
        for n, v in zip(ARM_JOINTS, j.as_tuple(), strict=True)
    )


async def test_glove_ingest_replay_drives_the_servo_model_within_limits(
    mosquitto: MosquittoBroker, make_bus: BusFactory, start_arm: StartArm, site: str
) -> None:
    cmds, states, _ = await watch(make_bus)
    twin = await make_bus("twin", user="twin_state")
    await twin.publish(TWIN_MODE, mode("Real2Digital"))
    await start_arm(ArmSettings(glove="glove1"))
    await states.wait_for(lambda s: s.mode == "Real2Digital")
    env = os.environ | {
        "GREENTWIN_MQTT_HOST": mosquitto.host,
        "GREENTWIN_MQTT_PORT": str(mosquitto.port),
        "GREENTWIN_MQTT_SITE": site,
        "GREENTWIN_GLOVE_MQTT_USERNAME": "glove_ingest",
        "GREENTWIN_GLOVE_MQTT_PASSWORD": mosquitto.passwords["glove_ingest"],
        "GREENTWIN_GLOVE_SOURCE": "replay",
        "GREENTWIN_GLOVE_REPLAY_PATH": str(FIXTURES / "asl_small" / "001"),
        "GREENTWIN_GLOVE_LOOP": "false",
        "GREENTWIN_GLOVE_LOG_FORMAT": "text",
    }
    proc = await asyncio.create_subprocess_exec(
        sys.executable,
        "-m",
        "services.glove_ingest",
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        # Six takes of 1.5 s at 50 Hz; wait until the commander followed most of them.
        async with asyncio.timeout(40):
            while sum(1 for c in cmds.items if c.source == "glove") < 300:
                await asyncio.sleep(0.1)
    finally:
        proc.send_signal(signal.SIGTERM)
        _, err = await asyncio.wait_for(proc.communicate(), 20)
    glove = [c for c in cmds.items if c.source == "glove"]
    assert all(inside(c.joints) for c in cmds.items)
    reported = [s.reported for s in states.items if s.reported is not None]
    assert reported and all(inside(r) for r in reported)
    moving = [s for s in states.items if s.status == "simulated" and s.reported is not None]
    assert moving, "the servo model never reported while following the glove"
    # The arm really moved: the elbow (mean finger flexion) spans a good part of its range.
    elbows = [c.joints.elbow for c in glove]
    assert max(elbows) - min(elbows) > 10.0, err.decode()[-2000:]
