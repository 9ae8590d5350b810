"""`greentwin up` checks its inputs, its ports and the checkout's lock before starting anything."""

from __future__ import annotations

import fcntl
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from services.stack.broker import REPO_ROOT, free_port
from services.stack.up import UpOptions, UpRefused, choose_port, lock_run_dir, port_free, up

GREENTWIN = (sys.executable, "-m", "services.stack.cli")


def test_a_missing_recording_is_refused_before_anything_starts() -> None:
    t0 = time.monotonic()
    out = subprocess.run(
        [*GREENTWIN, "up", "--recording", "/does/not/exist", "--no-nodered"],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 2, out.stdout + out.stderr
    assert "--recording /does/not/exist: no such file or folder" in out.stdout
    assert "broker" not in out.stdout and "online" not in out.stdout
    assert time.monotonic() - t0 < 60  # a process start, not a stack start (loaded machine)


def _listening() -> socket.socket:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen()
    return s


async def test_a_busy_port_is_refused_before_anything_starts(tmp_path: Path) -> None:
    said: list[str] = []
    with _listening() as busy:
        port = busy.getsockname()[1]
        opts = UpOptions(
            duration_s=0,
            recording=None,
            site="gh1",
            nodered=False,
            greenhouse=False,
            ready_timeout_s=1,
            twin_port=port,
            broker_port=free_port(),  # a system broker may hold 1883
        )
        code = await up(opts, said.append, run_dir=tmp_path / "run")
    assert code == 2, said
    assert any(f"port {port} is busy" in s and "--twin-port" in s for s in said), said
    assert "--allow-other-ports" in said[-1]
    assert not any("broker:" in s for s in said), said
    assert not (tmp_path / "run" / "broker").exists()


def test_another_port_only_when_allowed_and_then_said() -> None:
    said: list[str] = []
    with _listening() as busy:
        port = busy.getsockname()[1]
        with pytest.raises(UpRefused, match=f"port {port} is busy"):
            choose_port("the twin", port, "--twin-port", False, said.append)
        other = choose_port("the twin", port, "--twin-port", True, said.append)
    assert other != port
    assert said == [f"  port {port} is busy: the twin on {other} instead (--allow-other-ports)"]


def test_a_port_in_time_wait_is_not_busy() -> None:
    srv = socket.socket()
    srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    srv.bind(("127.0.0.1", 0))
    srv.listen()
    port = srv.getsockname()[1]
    client = socket.create_connection(("127.0.0.1", port))
    conn, _ = srv.accept()
    conn.close()  # the server closes first: its side of the connection goes to TIME-WAIT
    time.sleep(0.05)
    client.close()
    srv.close()
    assert port_free(port)


def test_one_stack_per_checkout_and_a_refused_one_keeps_the_first_ones_files(
    tmp_path: Path,
) -> None:
    run = tmp_path / "run"
    (run / "logs").mkdir(parents=True)
    (run / "logs" / "old.log").write_text("the previous run's, cleared by the next up")
    fd = lock_run_dir(run)
    try:
        assert not (run / "logs").exists()
        (run / "logs").mkdir()
        (run / "logs" / "twin_state.log").write_text("the running stack's")
        with pytest.raises(UpRefused, match=f"another `greentwin up` \\(pid {os.getpid()}\\)"):
            lock_run_dir(run)
        assert (run / "logs" / "twin_state.log").read_text() == "the running stack's"
    finally:
        os.close(fd)
    os.close(lock_run_dir(run))  # released with its holder: no stale lock


def test_a_second_up_in_the_checkout_is_refused_and_deletes_nothing() -> None:
    run = REPO_ROOT / ".greentwin" / "run"
    run.mkdir(parents=True, exist_ok=True)
    fd = os.open(run / "up.lock", os.O_RDWR | os.O_CREAT, 0o600)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            pytest.skip("a real `greentwin up` holds this checkout's lock")
        os.ftruncate(fd, 0)
        os.write(fd, b"4242\n")
        marker = run / "first-stack-was-here"
        marker.write_text("x")
        out = subprocess.run(
            [*GREENTWIN, "up", "--no-nodered", "--duration", "1"],
            cwd=REPO_ROOT,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert out.returncode == 2, out.stdout + out.stderr
        assert "another `greentwin up` (pid 4242) is running in this checkout" in out.stdout
        assert marker.exists()
        assert "broker" not in out.stdout
    finally:
        (run / "first-stack-was-here").unlink(missing_ok=True)
        os.close(fd)
