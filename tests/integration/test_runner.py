"""A service process started the one way (`run_service`) against the real broker."""

from __future__ import annotations

import subprocess
import sys

import pytest

from services.stack.broker import MosquittoBroker

pytestmark = pytest.mark.integration

CHILD = """
import sys
from shared.runner import run_service
from shared.settings import BusSettings, ServiceSettings

async def body(bus):
    await bus.wait_connected(5)
    print("connected", bus.socket_nodelay(), flush=True)

host, port, user, password = sys.argv[1:]
settings = ServiceSettings(mqtt_username=user, mqtt_password=password, log_format="text")
sys.exit(run_service("child", settings, body, BusSettings(host=host, port=int(port))))
"""


def run_child(
    broker: MosquittoBroker, user: str, password: str
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", CHILD, broker.host, str(broker.port), user, password],
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
    )


def test_refused_login_exits_2_with_a_clear_message(mosquitto: MosquittoBroker) -> None:
    out = run_child(mosquitto, "predictor", "wrong-password")
    assert out.returncode == 2
    assert "refused the connection" in out.stderr
    assert "MQTT_USERNAME/PASSWORD" in out.stderr


def test_body_runs_beside_the_session_with_nodelay(mosquitto: MosquittoBroker) -> None:
    # The body returns once connected; the session loop goes on until SIGTERM.
    with subprocess.Popen(
        [
            sys.executable,
            "-c",
            CHILD,
            mosquitto.host,
            str(mosquitto.port),
            "predictor",
            mosquitto.passwords["predictor"],
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    ) as proc:
        try:
            assert proc.stdout is not None
            assert proc.stdout.readline().strip() == "connected True"
            proc.terminate()  # SIGTERM: the runner cancels its tasks and exits cleanly
            assert proc.wait(timeout=10) == 0
        finally:
            if proc.poll() is None:
                proc.kill()
