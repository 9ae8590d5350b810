"""The supervisor's stop: a slow but clean stop is said to be one; only a silent child is
killed; the grace grows with the machine's load."""

from __future__ import annotations

import asyncio
import sys
from pathlib import Path

from services.stack.plan import Proc
from services.stack.supervisor import Supervisor, scaled_grace

SLOW = """
import signal, sys, time
def stop(*_):
    print("stopping: flushing state", flush=True)
    time.sleep(1.3)
    print("stopped", flush=True)
    sys.exit(0)
signal.signal(signal.SIGTERM, stop)
print("ready", flush=True)
while True:
    time.sleep(1)
"""
DEAF = """
import signal, time
signal.signal(signal.SIGTERM, signal.SIG_IGN)
print("ready", flush=True)
while True:
    time.sleep(1)
"""


async def _stopped(tmp_path: Path, code: str) -> tuple[list[str], int | None]:
    said: list[str] = []
    sup = Supervisor(
        [Proc("child", (sys.executable, "-c", code), {})],
        tmp_path / "logs",
        said.append,
        grace_s=1.0,
    )
    await sup.start()
    log = tmp_path / "logs" / "child.log"
    async with asyncio.timeout(30):
        while "ready" not in (log.read_text() if log.exists() else ""):
            await asyncio.sleep(0.05)
    await sup.stop()
    proc = sup.children[0].proc
    assert proc is not None
    return said, proc.returncode


async def test_a_child_that_stops_cleanly_but_late_is_not_called_killed(tmp_path: Path) -> None:
    said, code = await _stopped(tmp_path, SLOW)
    assert code == 0, said
    assert not any("killed" in s for s in said), said
    assert any("child stopped slowly but cleanly" in s and "load" in s for s in said), said


async def test_a_child_that_ignores_sigterm_silently_is_killed(tmp_path: Path) -> None:
    said, code = await _stopped(tmp_path, DEAF)
    assert code == -9
    assert any("child ignored SIGTERM for" in s and "killed" in s for s in said), said


def test_the_grace_grows_with_the_load_per_core() -> None:
    assert scaled_grace(10.0, load1=0.5, cpus=2) == 10.0
    assert scaled_grace(10.0, load1=6.0, cpus=2) == 30.0
    assert scaled_grace(10.0, load1=100.0, cpus=2) == 60.0  # at most 6×
