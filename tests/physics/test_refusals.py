"""A colliding target refused end to end: over REST (409, before anything is published) and
over MQTT (the arm commander holds, the reason in arm/{arm}/state), through a real Mosquitto,
the real twin and the real arm commander with its physics arm, both given a user's layout."""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest

from services.arm_commander.settings import ArmSettings
from shared.armmodel.guard import CollisionGuard
from shared.armmodel.scene import default_scene, load_scene
from shared.schemas import ArmCommand, ArmJoints, ArmState, ArmTarget, TwinState, now_ns
from shared.topics import ARM_COMMAND, ARM_STATE, TWIN_ARM_TARGET
from tests.arm.conftest import Inbox, StartArm
from tests.conftest import BusFactory
from tests.twin.conftest import OPERATOR, VIEWER, Twin, TwinFactory
from tests.twin.test_api import set_mode

pytestmark = pytest.mark.integration
RACK = Path(__file__).resolve().parents[1] / "fixtures" / "physics" / "scene_rack_in_reach.json"
INTO_POST = {"base": -24.0, "shoulder": 60.0, "elbow": 42.0, "wrist_pitch": 0.0,
             "wrist_roll": 0.0, "gripper": 34.0}  # fmt: skip
PAST_POST = dict(INTO_POST, base=-40.0)  # clear itself; the way there from the safe pose is not


async def test_the_page_gets_the_arm_model_and_the_scene(twin: Twin) -> None:
    async with twin.client(VIEWER) as viewer, twin.client() as nobody:
        assert (await nobody.get("/api/v1/arm/model")).status_code == 401
        m = (await viewer.get("/api/v1/arm/model")).json()
        assert [b["name"] for b in m["bodies"]][:3] == ["arm", "base", "shoulder"]
        assert m["mount_pos"] == [-0.12, 0.05, 0.0] and m["limits_deg"]["elbow"] == [-10, 120]
        assert m["servos"]["gripper"] == ["jaw_left", "jaw_right"]
        sc = (await viewer.get("/api/v1/scene")).json()
        assert sc == default_scene().model_dump(mode="json")


async def test_a_colliding_operator_target_is_answered_409_and_never_published(
    start_twin: TwinFactory, start_arm: StartArm, make_bus: BusFactory
) -> None:
    targets: Inbox[ArmTarget] = Inbox()
    await make_bus("watch", setup=lambda b: b.subscribe(TWIN_ARM_TARGET, targets))
    await start_arm(ArmSettings(scene_file=RACK, default_mode="Digital2Real"))
    twin = await start_twin(scene_file=RACK)
    await set_mode(twin, "Digital2Real")
    async with twin.client(OPERATOR) as op, twin.client(VIEWER) as viewer:
        assert (await viewer.get("/api/v1/scene")).json()["name"].startswith("a user's bay")
        r = await op.post("/api/v1/arm/target", json={"joints": INTO_POST})
        assert r.status_code == 409, r.text
        assert r.json()["detail"].startswith("collision: jaw_left would hit seedling_rack.post")
        r = await op.post("/api/v1/arm/target", json={"joints": dict(INTO_POST, base=10.0)})
        assert r.status_code == 200 and r.json()["outcome"] == "accepted"
    assert [t.joints.base for t in targets.items] == [10.0]  # the refused one never left


async def test_a_target_through_a_post_over_mqtt_holds_the_arm_with_the_reason_in_state(
    start_twin: TwinFactory, start_arm: StartArm, make_bus: BusFactory
) -> None:
    cmds: Inbox[ArmCommand] = Inbox()
    states: Inbox[ArmState] = Inbox()

    def setup(b: object) -> None:
        b.subscribe(ARM_COMMAND, cmds)  # type: ignore[attr-defined]
        b.subscribe(ARM_STATE, states)  # type: ignore[attr-defined]

    await make_bus("watch", setup=setup)
    await start_arm(ArmSettings(scene_file=RACK, default_mode="Digital2Real"))
    twin = await start_twin(scene_file=RACK)
    await set_mode(twin, "Digital2Real")
    sender = await make_bus("twin_as_sender", user="twin_state")
    t = now_ns()
    await sender.publish(
        TWIN_ARM_TARGET,
        ArmTarget(
            arm="arm1",
            correlation_id="through-the-post",
            joints=ArmJoints(**PAST_POST),
            t_issued_ns=t,
            expires_ns=t + 3_000_000_000,
            issued_by="test",
        ),
    )
    st = await states.wait_for(lambda s: s.collision is not None, timeout=5)
    assert st.status == "halted" and st.collision is not None
    assert st.collision.obstacle == "seedling_rack.post"
    assert st.detail.startswith(f"collision: {st.collision.link} would hit seedling_rack.post")
    check = CollisionGuard(load_scene(RACK))
    assert cmds.items and all(check.pose(c.joints.as_tuple()) is None for c in cmds.items)
    assert min(c.joints.base for c in cmds.items) > -32  # held short of the post
    # the twin carries the refusal to the page
    async with twin.client(VIEWER) as viewer:
        for _ in range(100):
            state = TwinState.model_validate_json((await viewer.get("/api/v1/state")).text)
            if state.arms and state.arms[0].collision is not None:
                break
            await asyncio.sleep(0.02)
        assert state.arms[0].collision is not None
        assert state.arms[0].collision.obstacle == "seedling_rack.post"
