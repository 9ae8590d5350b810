"""Every `python -m services.<name>` is one typer command whose flags are its settings; an
invalid setting (environment or flag) exits 2 naming the variable, before any connection."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SERVICES = {
    "glove_ingest": "GREENTWIN_GLOVE_",
    "predictor": "GREENTWIN_PREDICTOR_",
    "arm_commander": "GREENTWIN_ARM_",
    "twin_state": "GREENTWIN_TWIN_",
    "latency_probe": "GREENTWIN_PROBE_",
    "greenhouse_sim": "GREENTWIN_GREENHOUSE_",
}


def run(service: str, *args: str, **env: str) -> subprocess.CompletedProcess[str]:
    clean = {k: v for k, v in os.environ.items() if not k.startswith("GREENTWIN_")}
    return subprocess.run(
        [sys.executable, "-m", f"services.{service}", *args],
        cwd=ROOT,
        env={**clean, **env},
        capture_output=True,
        text=True,
        timeout=60,
    )


@pytest.mark.parametrize("service", sorted(SERVICES))
def test_an_invalid_setting_exits_2_naming_it(service: str) -> None:
    prefix = SERVICES[service]
    out = run(service, **{f"{prefix}METRICS_PORT": "99999"})
    assert out.returncode == 2, out.stderr[-2000:]
    assert f"invalid configuration: {prefix}METRICS_PORT" in out.stderr, out.stderr[-2000:]
    assert "Traceback" not in out.stderr
    flag = run(service, "--log-format", "xml")
    assert flag.returncode == 2, flag.stderr[-2000:]
    assert f"invalid configuration: {prefix}LOG_FORMAT (--log_format)" in flag.stderr


@pytest.mark.parametrize("service", sorted(SERVICES))
def test_help_lists_the_settings_as_flags(service: str) -> None:
    out = run(service, "--help", COLUMNS="400")
    assert out.returncode == 0, out.stderr[-2000:]
    assert "--log_format" in out.stdout and f"{SERVICES[service]}LOG_FORMAT" in out.stdout
