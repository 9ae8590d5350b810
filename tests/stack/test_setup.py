"""scripts/setup.sh's helpers: waiting for the package lock, and quiet installers."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

from services.stack.broker import REPO_ROOT

LOCKED = "E: Could not get lock /var/lib/dpkg/lock-frontend. It is held by process 4242 (apt-get)"


def _fake_apt(tmp_path: Path, locked_calls: int) -> Path:
    """An apt-get that reports the lock held for its first `locked_calls` calls."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    fake = bin_dir / "apt-get"
    fake.write_text(
        "#!/bin/bash\n"
        f"n=$(( $(cat {tmp_path}/calls 2>/dev/null || echo 0) + 1 )); echo $n > {tmp_path}/calls\n"
        f'if [ $n -le {locked_calls} ]; then echo "{LOCKED}" >&2; exit 100; fi\n'
        'echo "Reading package lists..."; echo "$*" > ' + f"{tmp_path}/args\n"
    )
    fake.chmod(0o755)
    return bin_dir


def _run(
    tmp_path: Path, bin_dir: Path, script: str, wait_s: str
) -> subprocess.CompletedProcess[str]:
    env = {
        **os.environ,
        "PATH": f"{bin_dir}:{os.environ['PATH']}",
        "GREENTWIN_APT_LOCK_WAIT_S": wait_s,
        "GREENTWIN_APT_RETRY_S": "0.1",
    }
    # need_root would use sudo when not root: the fake needs neither.
    prelude = '. scripts/setup-lib.sh; need_root() { "$@"; }; '
    return subprocess.run(
        ["bash", "-c", prelude + script],
        cwd=REPO_ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_apt_get_waits_for_the_package_lock_and_says_so_once(tmp_path: Path) -> None:
    out = _run(tmp_path, _fake_apt(tmp_path, 3), "apt_get install -y -qq mosquitto", "30")
    assert out.returncode == 0, out.stdout + out.stderr
    assert out.stdout.count("holds the package lock; waiting") == 1, out.stdout
    assert "Reading package lists" not in out.stdout + out.stderr  # quiet when it works
    assert (tmp_path / "calls").read_text().strip() == "4"
    assert "DPkg::Lock::Timeout" in (tmp_path / "args").read_text()


def test_apt_get_gives_up_on_a_lock_held_too_long_with_a_clear_message(tmp_path: Path) -> None:
    out = _run(tmp_path, _fake_apt(tmp_path, 10_000), "apt_get update -qq", "1")
    assert out.returncode == 100, out.stdout + out.stderr
    assert "still held after 1 s" in out.stderr
    assert LOCKED in out.stderr


def test_another_apt_failure_is_not_waited_for(tmp_path: Path) -> None:
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "apt-get").write_text(
        "#!/bin/bash\necho 'E: Unable to locate package nope' >&2\nexit 100\n"
    )
    (bin_dir / "apt-get").chmod(0o755)
    out = _run(tmp_path, bin_dir, "apt_get install -y nope", "30")
    assert out.returncode == 100
    assert "waiting" not in out.stdout
    assert "Unable to locate package nope" in out.stderr


def test_quiet_shows_an_installer_only_when_it_fails(tmp_path: Path) -> None:
    log = tmp_path / "logs" / "pip.log"
    ok = _run(tmp_path, tmp_path, f"quiet {log} bash -c 'echo BuildBackendWarning >&2'", "1")
    assert ok.returncode == 0 and ok.stdout == ok.stderr == ""
    assert "BuildBackendWarning" in log.read_text()
    bad = _run(tmp_path, tmp_path, f"quiet {log} bash -c 'echo it broke; exit 3'", "1")
    assert bad.returncode == 3
    assert "it broke" in bad.stderr and str(log) in bad.stderr
