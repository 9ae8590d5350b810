"""The arm board's firmware: host tests, the AVR build, and a simavr run over a pty."""

from __future__ import annotations

import asyncio
import os
import re
import shutil
import subprocess
import time
import tty
from collections.abc import Iterator
from pathlib import Path

import pytest

from services.arm_commander import frames
from services.arm_commander.settings import ArmSettings
from shared.topics import TWIN_ARM_TARGET, TWIN_MODE
from tests.arm.conftest import StartArm
from tests.arm.test_service import mode, target, watch
from tests.conftest import BusFactory

FW = Path(__file__).resolve().parents[2] / "firmware" / "arm"
ELF = FW / "arm" / "build-uno" / "arm_board.elf"
HAVE_GXX = shutil.which("g++") is not None and shutil.which("make") is not None
HAVE_AVR = Path("/usr/share/arduino/Arduino.mk").exists() and shutil.which("avr-gcc") is not None
HAVE_SIMAVR = Path("/usr/include/simavr/sim_avr.h").exists()
# Safe pose (0, 30, 60, 0, 0, 10)° → pulse widths from the board's channel table.
SAFE = (0.0, 30.0, 60.0, 0.0, 0.0, 10.0)
SAFE_TICKS = (307, 307, 321, 307, 307, 228)  # 1500, 1500, 1567, 1500, 1500, 1111 µs
WATCHDOG_MS = 300


def make(*targets: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        ["make", "-C", str(FW), *targets], capture_output=True, text=True, timeout=300, check=False
    )


@pytest.mark.skipif(not HAVE_GXX, reason="g++/make not installed")
def test_host_unit_tests_pass_on_the_golden_frames() -> None:
    out = make("test")
    assert out.returncode == 0, out.stdout + out.stderr
    m = re.search(r"(\d+) checks, 0 failures", out.stdout)
    assert m and int(m.group(1)) >= 100


@pytest.fixture(scope="module")
def avr_elf() -> Path:
    if not HAVE_AVR:
        pytest.skip("arduino-mk / avr-gcc not installed")
    out = make("avr")
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert ELF.exists()
    return ELF


def test_avr_build_fits_an_uno(avr_elf: Path) -> None:
    out = subprocess.run(
        ["avr-size", "-A", str(avr_elf)], capture_output=True, text=True, check=True
    )
    sizes = {
        ln.split()[0]: int(ln.split()[1])
        for ln in out.stdout.splitlines()[2:]
        if ln.strip() and ln.split()[1].isdigit()
    }
    assert sizes[".text"] + sizes.get(".data", 0) < 32 * 1024 - 512  # flash less the bootloader
    assert sizes.get(".data", 0) + sizes.get(".bss", 0) < 2048  # SRAM


def read_frames(fd: int, parser: frames.FrameParser, seconds: float) -> list[frames.Frame]:
    got: list[frames.Frame] = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            got.extend(parser.feed(os.read(fd, 4096)))
        except BlockingIOError:
            time.sleep(0.002)
    return got


@pytest.mark.skipif(not HAVE_SIMAVR, reason="libsimavr-dev not installed")
def test_simavr_run_sets_the_pulse_widths_and_the_watchdog_stops_them(
    avr_elf: Path, tmp_path: Path
) -> None:
    built = make("build-sim/arm_sim")
    assert built.returncode == 0, built.stderr
    log = tmp_path / "sim.log"
    with log.open("w") as sink:
        proc = subprocess.Popen(
            [str(FW / "build-sim" / "arm_sim"), str(avr_elf), "20"],
            stdout=sink,
            stderr=subprocess.PIPE,
            text=True,
        )
    try:
        line = ""
        deadline = time.monotonic() + 10
        while not line.startswith("pty "):
            assert proc.poll() is None and time.monotonic() < deadline, "harness did not start"
            time.sleep(0.01)
            line = next((ln for ln in log.read_text().splitlines() if ln.startswith("pty ")), "")
        fd = os.open(line.split()[1], os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(fd)
        time.sleep(0.2)  # let the board boot (setup releases every output)
        parser = frames.FrameParser()
        replies: list[frames.Frame] = []
        far = (170.0, *SAFE[1:])  # beyond the base's ±90° limit: the board clamps it
        os.write(fd, frames.encode_command(1, far))
        replies += read_frames(fd, parser, 0.1)
        for seq in range(2, 22):  # 50 Hz for 0.4 s, ending on the safe pose
            os.write(fd, frames.encode_command(seq, SAFE))
            replies += read_frames(fd, parser, 0.02)
        replies += read_frames(fd, parser, WATCHDOG_MS / 1000 + 0.5)
        os.close(fd)
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=10)
    out = log.read_text()
    lines = out.splitlines()
    assert any(ln.startswith("prescale 121") for ln in lines), out[:2000]
    pwm = [
        {k: float(v) for k, v in re.findall(r"(\w+)=([\d.]+)", ln)}
        for ln in lines
        if ln.startswith("pwm ")
    ]
    rx = [int(m.group(1)) for ln in lines if (m := re.match(r"rx t_us=(\d+)", ln))]
    acks = {f.ack()[0]: f.ack()[1] for f in replies if f.kind == frames.ACK}
    states = [f for f in replies if f.kind == frames.STATE]
    assert acks.get(1) == frames.ACK_CLAMPED, acks
    assert sum(1 for s in range(2, 22) if acks.get(s) == frames.ACK_OK) >= 15
    assert states and [round(x, 2) for x in states[-1].joints_deg()] == list(SAFE)
    # The clamped command put the base at its 90° limit: 2500 µs (512 ticks).
    assert any(p["ch"] == 0 and p["off"] == 512 and p["full_off"] == 0 for p in pwm)
    # Then the safe pose, channel by channel.
    t_last_rx = max(rx)
    driven = [p for p in pwm if p["full_off"] == 0 and p["t_us"] <= t_last_rx + 5000]
    last = {int(p["ch"]): int(p["off"]) for p in driven}
    assert tuple(last[c] for c in range(6)) == SAFE_TICKS
    assert abs(next(p["us"] for p in reversed(driven) if p["ch"] == 2) - 1567) < 10
    # Silence: the watchdog releases all six outputs 300 ms after the last frame arrived.
    released = [p for p in pwm if p["full_off"] == 1 and p["t_us"] > t_last_rx]
    assert sorted(int(p["ch"]) for p in released) == list(range(6)), out[-2000:]
    delay_ms = (min(p["t_us"] for p in released) - t_last_rx) / 1000
    print(f"firmware watchdog released all outputs {delay_ms:.1f} ms after the last frame")
    assert WATCHDOG_MS - 25 <= delay_ms <= WATCHDOG_MS + 25, delay_ms
    assert "state=" not in err


@pytest.fixture
def simavr_board(avr_elf: Path, tmp_path: Path) -> Iterator[tuple[str, Path]]:
    """The AVR build running in the simavr harness: (its pty, its event log)."""
    if not HAVE_SIMAVR:
        pytest.skip("libsimavr-dev not installed")
    assert make("build-sim/arm_sim").returncode == 0
    log = tmp_path / "board.log"
    with log.open("w") as sink:
        proc = subprocess.Popen(
            [str(FW / "build-sim" / "arm_sim"), str(avr_elf), "60"], stdout=sink, text=True
        )
    try:
        deadline = time.monotonic() + 10
        pty = ""
        while not pty:
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.01)
            pty = next(
                (ln.split()[1] for ln in log.read_text().splitlines() if ln.startswith("pty ")), ""
            )
        yield pty, log
    finally:
        proc.terminate()
        proc.wait(timeout=10)


@pytest.mark.integration
async def test_commander_drives_the_simulated_board_and_digital2digital_leaves_it_alone(
    make_bus: BusFactory, start_arm: StartArm, simavr_board: tuple[str, Path]
) -> None:
    pty, log = simavr_board
    _cmds, states, replies = await watch(make_bus)
    twin = await make_bus("twin", user="twin_state")
    await twin.publish(TWIN_MODE, mode("Digital2Real"))
    await start_arm(ArmSettings(driver="serial", port=pty))
    await states.wait_for(lambda s: s.mode == "Digital2Real", timeout=10)
    await asyncio.sleep(0.3)  # the board boots
    for i in range(40):  # the twin streams its target at 20 Hz
        await twin.publish(TWIN_ARM_TARGET, target({"base": 20.0}, ttl_s=1.0, cid=f"e{i}"))
        await asyncio.sleep(0.05)
    r = await replies.wait_for(lambda r: r.correlation_id == "e39")
    assert r.outcome == "accepted"
    s = await states.wait_for(
        lambda s: s.driver == "serial" and s.reported is not None and s.reported.base >= 19.99,
        timeout=5,
    )
    assert s.status == "ok" and s.desired is not None
    # The board reports what it set; here the commander's desired pose (inside its limits).
    assert s.reported is not None and abs(s.reported.base - s.desired.base) < 0.5
    # On the board's PWM: base 20° → 1500 + 222 µs → 353 ticks.
    events = log.read_text().splitlines()
    assert any("ch=0 off=353 full_off=0" in ln for ln in events), events[-20:]

    await twin.publish(TWIN_MODE, mode("Digital2Digital"))
    await states.wait_for(lambda s: s.mode == "Digital2Digital", timeout=5)
    n_rx = sum(1 for ln in log.read_text().splitlines() if ln.startswith("rx "))
    for i in range(10):
        await twin.publish(TWIN_ARM_TARGET, target({"base": -30.0}, cid=f"d{i}"))
        await asyncio.sleep(0.05)
    await replies.wait_for(lambda r: r.correlation_id == "d9")
    await asyncio.sleep(0.6)
    events = log.read_text().splitlines()
    rx_after = sum(1 for ln in events if ln.startswith("rx ")) - n_rx
    assert rx_after <= 1  # at most a frame already in flight when the mode changed
    # The board saw nothing more: its watchdog released the servos.
    tail = [ln for ln in events if ln.startswith("pwm")][-6:]
    assert all("full_off=1" in ln for ln in tail), tail
