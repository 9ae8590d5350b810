"""The serial driver over a real pty: Digital2Digital writes nothing; other modes frame, ack."""

from __future__ import annotations

import asyncio
import contextlib
import os
import tty
from collections.abc import Iterator

import pytest

from services.arm_commander import frames, metrics
from services.arm_commander.serial_link import HardwareRefused, SerialDriver
from services.arm_commander.settings import ArmSettings
from shared.schemas import ARM_JOINTS, ArmCommand, ArmJoints, now_ns
from shared.topics import TWIN_ARM_TARGET, TWIN_MODE
from tests.arm.conftest import StartArm
from tests.arm.test_service import mode, target, watch
from tests.conftest import BusFactory

pytestmark = pytest.mark.integration


@pytest.fixture
def pty_pair() -> Iterator[tuple[int, str]]:
    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    yield master, os.ttyname(slave)
    os.close(master)
    os.close(slave)


async def read_for(fd: int, seconds: float) -> bytes:
    out = bytearray()
    loop = asyncio.get_running_loop()
    end = loop.time() + seconds
    while loop.time() < end:
        with contextlib.suppress(BlockingIOError):
            out.extend(os.read(fd, 4096))
        await asyncio.sleep(0.01)
    return bytes(out)


def command(seq: int) -> ArmCommand:
    t = now_ns()
    j = ArmJoints(**dict.fromkeys(ARM_JOINTS, 0.0))
    return ArmCommand(arm="arm1", seq=seq, joints=j, t_ns=t, expires_ns=t + 10**8, source="twin")


async def test_driver_refuses_hardware_frames_in_digital2digital(
    pty_pair: tuple[int, str],
) -> None:
    master, port = pty_pair
    current = ["Digital2Digital"]
    drv = SerialDriver("arm1", port, 115200, mode=lambda: current[0])  # type: ignore[arg-type,return-value]
    task = asyncio.create_task(drv.run())
    try:
        async with asyncio.timeout(5):
            while drv._writer is None:
                await asyncio.sleep(0.01)
        with pytest.raises(HardwareRefused):
            await drv.send(command(1))
        assert await read_for(master, 0.3) == b""
        current[0] = "Digital2Real"
        assert await drv.send(command(2))
        got = frames.FrameParser().feed(await read_for(master, 0.3))
        assert [f.seq for f in got] == [2]
        t = now_ns()
        late = command(3).model_copy(update={"expires_ns": t - 1})
        assert await drv.send(late) is False  # never executed late
        assert await read_for(master, 0.2) == b""
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


async def test_digital2digital_run_produces_no_hardware_frame_then_digital2real_does(
    make_bus: BusFactory, start_arm: StartArm, pty_pair: tuple[int, str]
) -> None:
    master, port = pty_pair
    cmds, states, replies = await watch(make_bus)
    twin = await make_bus("twin", user="twin_state")
    await twin.publish(TWIN_MODE, mode("Digital2Digital"))
    svc = await start_arm(ArmSettings(driver="serial", port=port))
    await states.wait_for(lambda s: s.mode == "Digital2Digital")
    for i in range(10):
        await twin.publish(TWIN_ARM_TARGET, target({"base": 3.0 * i}, cid=f"d2d-{i}"))
        await asyncio.sleep(0.05)
    r = await replies.wait_for(lambda r: r.correlation_id == "d2d-9")
    assert r.outcome == "accepted"
    wire = await read_for(master, 0.8)
    assert wire == b"", f"{len(wire)} bytes reached the arm board in Digital2Digital"
    sim = states.items[-1]
    assert sim.status == "simulated" and sim.driver == "servo_model"
    assert sim.reported is not None and sim.reported.base > 0  # the servo model moved instead
    assert cmds.items == []  # and no arm command was published either
    assert svc.c.hardware.sent == 0  # type: ignore[attr-defined]

    # The same run in Digital2Real does reach the wire: the test above could fail.
    await twin.publish(TWIN_MODE, mode("Digital2Real"))
    await states.wait_for(lambda s: s.mode == "Digital2Real")
    await twin.publish(TWIN_ARM_TARGET, target({"base": 20.0}, cid="d2r"))
    wire = await read_for(master, 0.5)
    got = frames.FrameParser().feed(wire)
    assert got and all(f.kind == frames.CMD for f in got)
    assert len(cmds.items) >= len(got) - 1


async def test_board_acks_and_reported_state_are_kept_apart_from_desired(
    make_bus: BusFactory, start_arm: StartArm, pty_pair: tuple[int, str]
) -> None:
    master, port = pty_pair
    _cmds, states, replies = await watch(make_bus)
    twin = await make_bus("twin", user="twin_state")
    await twin.publish(TWIN_MODE, mode("Digital2Real"))
    arm = "arm1"
    svc = await start_arm(ArmSettings(driver="serial", port=port, arm=arm))
    await states.wait_for(lambda s: s.mode == "Digital2Real")
    parser = frames.FrameParser()

    async def board() -> None:
        """A fake arm board: acks every command, reports 1° less on the base."""
        seq = 0
        while True:
            data = await read_for(master, 0.02)
            for f in parser.feed(data):
                seq += 1
                if seq == 3:
                    os.write(master, b"\xa5garbage" + frames.encode_ack(0, 0, 0)[:-1] + b"?")
                j = list(f.joints_deg())
                j[0] -= 1.0
                os.write(master, frames.encode_ack(seq, f.seq, 0))
                os.write(master, frames.encode_state(seq, j, 0))

    bad_before = sum(
        metrics.BAD_FRAMES.labels(arm, r)._value.get()  # type: ignore[attr-defined]
        for r in ("noise", "bad_crc", "bad_length", "unknown_type")
    )
    task = asyncio.create_task(board())
    try:
        for i in range(20):
            await twin.publish(TWIN_ARM_TARGET, target({"base": 10.0}, ttl_s=2, cid=f"t{i}"))
            await asyncio.sleep(0.03)
        await replies.wait_for(lambda r: r.correlation_id == "t19")
        s = await states.wait_for(
            lambda s: (
                s.status == "ok"
                and s.reported is not None
                and s.desired is not None
                and s.desired.base > 5
            ),
            timeout=5,
        )
        assert s.driver == "serial"
        assert s.reported is not None and s.desired is not None
        assert svc.serial is not None and svc.serial.acks >= 10
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
    bad_after = sum(
        metrics.BAD_FRAMES.labels(arm, r)._value.get()  # type: ignore[attr-defined]
        for r in ("noise", "bad_crc", "bad_length", "unknown_type")
    )
    assert bad_after > bad_before  # the garbage was counted, and the link went on
