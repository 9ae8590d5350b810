"""`greentwin up` on this machine, and its supervisor's handling of a dying process."""

from __future__ import annotations

import asyncio
import os
import re
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from services.stack.broker import REPO_ROOT
from services.stack.plan import Proc
from services.stack.supervisor import Supervisor


async def test_a_dying_process_is_reported_and_restarted(tmp_path: Path) -> None:
    said: list[str] = []
    marker = tmp_path / "runs"
    crash = Proc(
        "crasher",
        (sys.executable, "-c", f"open({str(marker)!r}, 'a').write('x'); print('boom'); exit(3)"),
        {},
    )
    sup = Supervisor([crash], tmp_path / "logs", said.append, max_restarts=1)
    await sup.start()
    async with asyncio.timeout(15):
        while not any("gave up" in s for s in said):
            await asyncio.sleep(0.05)
    await sup.stop()
    assert marker.read_text() == "xx"  # first run and one restart
    assert any("crasher exited with status 3" in s and "boom" in s for s in said)
    assert sup.dead() == ["crasher"]


SUPERVISED = """
import asyncio, sys
from pathlib import Path
from services.stack.plan import Proc
from services.stack.supervisor import Supervisor

pid_file, log_dir = sys.argv[1], sys.argv[2]
sleeper = f"import os, time; open({pid_file!r}, 'w').write(str(os.getpid())); time.sleep(60)"

async def main():
    sup = Supervisor([Proc("sleeper", (sys.executable, "-c", sleeper), {})], Path(log_dir), print)
    await sup.start()
    await asyncio.sleep(60)

asyncio.run(main())
"""


def test_children_do_not_outlive_a_killed_supervisor(tmp_path: Path) -> None:
    pid_file = tmp_path / "child.pid"
    with subprocess.Popen(
        [sys.executable, "-c", SUPERVISED, str(pid_file), str(tmp_path / "logs")], cwd=REPO_ROOT
    ) as parent:
        try:
            deadline = time.monotonic() + 15
            while not (pid_file.exists() and pid_file.read_text()) and time.monotonic() < deadline:
                time.sleep(0.05)
            child_pid = int(pid_file.read_text())
            parent.kill()  # SIGKILL: the supervisor gets no chance to clean up
            parent.wait()
            deadline = time.monotonic() + 10
            while _state(child_pid) != "Z" and time.monotonic() < deadline:
                time.sleep(0.05)
            assert _state(child_pid) == "Z", "the child outlived its killed supervisor"
        finally:
            if parent.poll() is None:
                parent.kill()


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2]
    except (OSError, IndexError):
        return "Z"


GREENTWIN = (sys.executable, "-m", "services.stack.cli")


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.timeout(300)
def test_greentwin_up_brings_the_stack_up_and_stops_cleanly() -> None:
    lines: list[str] = []
    twin_ok = False
    with subprocess.Popen(
        [*GREENTWIN, "up", "--duration", "12", "--ready-timeout", "120"],
        cwd=REPO_ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    ) as proc:
        assert proc.stdout is not None
        try:
            for line in proc.stdout:
                lines.append(line.rstrip())
                m = re.search(r"twin_state\s+(http://127\.0\.0\.1:\d+/)", line)
                if m:
                    with urllib.request.urlopen(m.group(1), timeout=10) as r:
                        twin_ok = r.status == 200 and "<html" in r.read().decode().lower()
            code = proc.wait(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
    text = "\n".join(lines)
    assert code == 0, text
    assert re.search(r"✓ all \d+ up in [\d.]+ s", text), text
    assert "exited with status" not in text, text
    assert twin_ok, text
    assert text.rstrip().endswith("✓ stopped")


def test_broker_mosquitto_is_passed_on_and_never_falls_back(tmp_path: Path) -> None:
    """`--broker mosquitto` without Mosquitto fails clearly instead of starting the embedded
    broker (which has no users or ACLs)."""
    env = {**os.environ, "GREENTWIN_MOSQUITTO_BINARY": str(tmp_path / "no-mosquitto")}
    out = subprocess.run(
        [*GREENTWIN, "up", "--broker", "mosquitto", "--duration", "1", "--no-nodered"],
        cwd=REPO_ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2, out.stdout + out.stderr
    assert "Mosquitto is not installed" in out.stdout
    assert "embedded" not in out.stdout.replace("not falling back to the embedded broker", "")
    assert "online" not in out.stdout
    bad = subprocess.run(
        [*GREENTWIN, "up", "--broker", "nats"], cwd=REPO_ROOT, capture_output=True, text=True
    )
    assert bad.returncode == 2 and "nats" in bad.stderr
