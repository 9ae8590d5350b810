"""The DT serial console over a real pty pair, with mode identifiers."""

from __future__ import annotations

import asyncio
import contextlib
import os
from collections.abc import Iterator

import pytest

from services.twin_state.console import ConsoleError, parse
from shared.topics import TWIN_ARM_TARGET
from tests.conftest import BusFactory
from tests.twin.conftest import TwinFactory
from tests.twin.replay import ServoModelArm


class Pty:
    """The far end of the serial line: what a person or a bench tool types and reads."""

    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        self._buf = b""

    async def ask(self, line: str, timeout: float = 5.0) -> str:
        os.write(self.master, line.encode() + b"\n")
        async with asyncio.timeout(timeout):
            while b"\n" not in self._buf:
                try:
                    self._buf += os.read(self.master, 4096)
                except BlockingIOError:
                    await asyncio.sleep(0.01)
        answer, _, self._buf = self._buf.partition(b"\n")
        return answer.decode().strip()

    async def until_open(self, line: str) -> str:
        """Ask until the console answers (it opens the device in the background), then drop
        the answers to the repeats."""
        async with asyncio.timeout(10):
            while True:
                try:
                    answer = await self.ask(line, timeout=0.5)
                    break
                except TimeoutError:
                    continue
        await asyncio.sleep(0.3)
        with contextlib.suppress(BlockingIOError):
            os.read(self.master, 65536)
        self._buf = b""
        return answer

    def close(self) -> None:
        os.close(self.master)
        os.close(self.slave)


@pytest.fixture
def pty_pair() -> Iterator[Pty]:
    p = Pty()
    yield p
    p.close()


def test_parse() -> None:
    assert parse("mode d2d").mode == "Digital2Digital"
    cmd = parse("D2R ARM 1 2 3 4 5 6")
    assert cmd.verb == "ARM" and cmd.mode == "Digital2Real" and cmd.values == (1, 2, 3, 4, 5, 6)
    assert parse("D2D HAND 1 2 3 4 5 6 7").verb == "HAND"
    assert parse("ESTOP hand in cell").text == "hand in cell"
    assert parse("reset cell clear").text == "cell clear"
    for bad in [
        "RESET",  # a reset needs a reason
        "",
        "MODE",
        "MODE X2Y",
        "D2D",
        "D2D ARM 1 2",
        "D2D ARM a b c d e f",
        "D2D FLY 1",
        "WHAT",
    ]:
        with pytest.raises(ConsoleError):
            parse(bad)


@pytest.mark.integration
async def test_console_drives_the_twin_in_digital2digital(
    pty_pair: Pty, start_twin: TwinFactory, make_bus: BusFactory
) -> None:
    arm = ServoModelArm()
    arm.bus = await make_bus(
        "arm", user="arm_commander", setup=lambda b: b.subscribe(TWIN_ARM_TARGET, arm.on_target)
    )
    twin = await start_twin(serial_port=pty_pair.path, console_role="admin")
    answer = await pty_pair.until_open("STATE")
    assert answer.startswith("OK STATE mode=R2D")
    assert (await pty_pair.ask("D2D ARM 0 30 60 0 0 20")).startswith("ERR mode:")
    assert (await pty_pair.ask("FLY")).startswith("ERR syntax:")
    assert (await pty_pair.ask("D2D ARM 0 30 999 0 0 20")).startswith("ERR")
    answer = await pty_pair.ask("MODE D2D")
    assert answer.startswith("OK MODE D2D") and twin.svc.model.mode == "Digital2Digital"
    answer = await pty_pair.ask("D2D ARM 5 30 60 0 0 20")
    assert answer == "OK ARM accepted 5.0 30.0 60.0 0.0 0.0 20.0"
    assert arm.targets[-1].issued_by.startswith("console:")
    v = twin.svc.model.version
    assert (await pty_pair.ask("D2D HAND 10 20 30 40 45 5 -5")).startswith("OK HAND")
    hand = twin.svc.model.hands["console"].real
    assert hand is not None and hand.hand.ring == 40 and twin.svc.model.version > v
    assert (await pty_pair.ask("D2R ARM 0 0 0 0 0 0")).startswith("ERR mode:")
    history = await twin.svc.events.query()
    assert [e.kind for e in history[:2]] == ["arm_target", "mode"]
    assert history[1].actor.startswith("console:")


@pytest.mark.integration
async def test_an_operator_console_may_not_switch_modes(
    pty_pair: Pty, start_twin: TwinFactory
) -> None:
    twin = await start_twin(serial_port=pty_pair.path, console_role="operator")
    answer = await pty_pair.until_open("MODE D2D")
    assert answer.startswith("ERR role:")
    assert twin.svc.model.mode == "Real2Digital"


def test_cli_console_sends_one_line_and_prints_the_answer() -> None:
    import threading

    from typer.testing import CliRunner

    from services.stack.cli import app

    master, slave = os.openpty()
    path = os.ttyname(slave)
    got: list[bytes] = []

    def far_end() -> None:  # plays the twin's console on the other end of the line
        buf = b""
        while b"\n" not in buf:
            buf += os.read(master, 1024)
        got.append(buf)
        os.write(master, b"OK STATE mode=D2D version=42\r\n")

    t = threading.Thread(target=far_end, daemon=True)
    t.start()
    try:
        result = CliRunner().invoke(app, ["twin", "console", path, "STATE", "--timeout", "5"])
    finally:
        t.join(5)
        os.close(master)
        os.close(slave)
    assert result.exit_code == 0, result.output
    assert result.output.strip() == "OK STATE mode=D2D version=42"
    assert got and got[0].strip() == b"STATE"
