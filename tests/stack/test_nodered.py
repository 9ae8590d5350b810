"""The real Node-RED (from nodered/package.json) with the project's settings.js and flows.json
against a real Mosquitto: the greenhouse rules fire and the dashboard answers."""

from __future__ import annotations

import asyncio
import os
import shutil
import subprocess
import urllib.request
from collections.abc import Iterator, Mapping
from pathlib import Path

import pytest

from services.stack.broker import REPO_ROOT, MosquittoBroker, free_port
from shared.schemas import GreenhouseAlert, GreenhouseCommand, GreenhouseTelemetry, now_ns
from shared.topics import GREENHOUSE_ALERT, GREENHOUSE_COMMAND, GREENHOUSE_TELEMETRY
from tests.conftest import BusFactory

pytestmark = [pytest.mark.integration, pytest.mark.slow]
NODERED = REPO_ROOT / "nodered"


@pytest.fixture
def nodered(mosquitto: MosquittoBroker, site: str, tmp_path: Path) -> Iterator[int]:
    if not (NODERED / "node_modules" / ".bin" / "node-red").exists():
        pytest.skip("Node-RED not installed: scripts/setup.sh runs npm ci in nodered/")
    if shutil.which("node") is None:
        pytest.skip("node is not installed")
    port = free_port()
    env = dict(
        os.environ,
        GREENTWIN_NODERED_MQTT_PASSWORD=mosquitto.passwords["nodered"],
        GREENTWIN_MQTT_HOST=mosquitto.host,
        GREENTWIN_MQTT_PORT=str(mosquitto.port),
        GREENTWIN_MQTT_SITE=site,
        NODERED_PORT=str(port),
        NODERED_USER_DIR=str(tmp_path / "nodered"),
        GREENTWIN_NODERED_SILENT_S="2",
        GREENTWIN_NODERED_WATER_LOW_PCT="20",
    )
    log = (tmp_path / "nodered.log").open("w")
    proc = subprocess.Popen(
        ["bash", str(NODERED / "start.sh")], env=env, stdout=log, stderr=subprocess.STDOUT
    )
    try:
        for _ in range(300):
            text = (tmp_path / "nodered.log").read_text()
            if "Connected to broker" in text:
                break
            if proc.poll() is not None:
                pytest.fail(f"Node-RED exited: {text[-2000:]}")
            subprocess.run(["sleep", "0.1"], check=True)
        else:
            pytest.fail(
                f"Node-RED did not connect: {(tmp_path / 'nodered.log').read_text()[-2000:]}"
            )
        yield port
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        log.close()


def telemetry(seq: int, node: str = "n1", **fields: object) -> GreenhouseTelemetry:
    return GreenhouseTelemetry(node=node, seq=seq, t_ns=now_ns(), **fields)  # type: ignore[arg-type]


async def test_rules_fire_and_dashboard_answers(make_bus: BusFactory, nodered: int) -> None:
    alerts: list[GreenhouseAlert] = []
    commands: list[GreenhouseCommand] = []

    async def on_alert(msg: GreenhouseAlert, params: Mapping[str, str]) -> None:
        alerts.append(msg)

    async def on_command(msg: GreenhouseCommand, params: Mapping[str, str]) -> None:
        commands.append(msg)

    def setup(bus: object) -> None:
        bus.subscribe(GREENHOUSE_ALERT, on_alert)  # type: ignore[attr-defined]
        bus.subscribe(GREENHOUSE_COMMAND, on_command)  # type: ignore[attr-defined]

    await make_bus("observer", user="greentwin_admin", setup=setup)
    node = await make_bus("greenhouse_sim", user="greenhouse_sim")

    # Normal climate: no alert. Then the tank runs low, then it gets hot: one alert each
    # (edge-triggered, not one per report), and the fans are switched on once.
    await node.publish(
        GREENHOUSE_TELEMETRY,
        telemetry(1, temperature_c=22, humidity_pct=60, water_level_pct=70),
        node="n1",
    )
    await node.publish_raw(GREENHOUSE_TELEMETRY, b"garbage that is not json", node="n1")
    for seq in (2, 3):
        await node.publish(
            GREENHOUSE_TELEMETRY,
            telemetry(seq, temperature_c=22, humidity_pct=60, water_level_pct=12),
            node="n1",
        )
    for seq in (4, 5):
        await node.publish(
            GREENHOUSE_TELEMETRY,
            telemetry(seq, temperature_c=33, humidity_pct=50, water_level_pct=12),
            node="n1",
        )
    async with asyncio.timeout(10):
        while {a.kind for a in alerts} < {"water_low", "temperature_out_of_band"} or not commands:
            await asyncio.sleep(0.05)
    await asyncio.sleep(0.5)
    kinds = [a.kind for a in alerts]
    assert kinds.count("water_low") == 1
    assert kinds.count("temperature_out_of_band") == 1
    assert [c.fan_on for c in commands] == [True]
    assert all(a.node == "n1" for a in alerts)
    assert abs(alerts[0].t_ns - now_ns()) < 60 * 10**9  # a real ns wall-clock stamp

    # Silence: no telemetry for > 2 s raises sensor_silent once.
    async with asyncio.timeout(10):
        while "sensor_silent" not in [a.kind for a in alerts]:
            await asyncio.sleep(0.1)
    await asyncio.sleep(1.5)
    assert [a.kind for a in alerts].count("sensor_silent") == 1

    def get(path: str) -> tuple[int, str]:
        with urllib.request.urlopen(f"http://127.0.0.1:{nodered}{path}", timeout=5) as r:
            return r.status, r.read().decode()

    status, body = await asyncio.to_thread(get, "/ui/")
    assert status == 200 and "<html" in body.lower()
