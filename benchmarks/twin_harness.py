"""Shared by the twin benchmarks: a private Mosquitto, the twin as a real subprocess
(`python -m services.twin_state`), a glove publisher replaying a real take, percentiles."""

from __future__ import annotations

import asyncio
import os
import subprocess
import sys
import tempfile
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import httpx
import numpy as np

from services.stack.broker import MosquittoBroker, free_port
from shared.mqtt import Bus
from shared.recordings import read_take
from shared.schemas import GloveSample, HandAngles, now_ns
from shared.settings import BusSettings
from shared.topics import GLOVE_SAMPLE

ROOT = Path(__file__).resolve().parents[1]
TAKE = ROOT / "tests" / "fixtures" / "asl_small" / "001" / "hello_seg00.csv"
ADMIN = "bench-admin-token-0123456789"
VIEWER = "bench-viewer-token-0123456789"


def pct(xs: list[float] | np.ndarray, q: float) -> float:
    return float(np.percentile(np.asarray(xs, dtype=np.float64), q)) if len(xs) else float("nan")


@dataclass
class Stack:
    broker: MosquittoBroker
    site: str
    url: str
    proc: subprocess.Popen[bytes]

    def bus(self, service: str, user: str) -> Bus:
        s = BusSettings(host=self.broker.host, port=self.broker.port, site=self.site)
        return Bus(
            service,
            s,
            username=user,
            password=self.broker.passwords[user],
            client_id=f"{service}-{uuid.uuid4().hex[:6]}",
        )


@contextmanager
def stack(rate_hz: float = 50.0) -> Iterator[Stack]:
    """Broker + twin subprocess; yields when /healthz answers 200."""
    with tempfile.TemporaryDirectory(prefix="twinbench") as tmp:
        broker = MosquittoBroker(Path(tmp) / "mosquitto")
        broker.start()
        site = f"bench{uuid.uuid4().hex[:6]}"
        port = free_port()
        env = {k: v for k, v in os.environ.items() if not k.startswith("GREENTWIN_")}
        env.update(
            GREENTWIN_MQTT_HOST=broker.host,
            GREENTWIN_MQTT_PORT=str(broker.port),
            GREENTWIN_MQTT_SITE=site,
            GREENTWIN_TWIN_MQTT_USERNAME="twin_state",
            GREENTWIN_TWIN_MQTT_PASSWORD=broker.passwords["twin_state"],
            GREENTWIN_TWIN_HTTP_PORT=str(port),
            GREENTWIN_TWIN_DB_PATH=f"{tmp}/ev.sqlite3",
            GREENTWIN_TWIN_TOKENS=f'{{"{ADMIN}": "admin", "{VIEWER}": "viewer"}}',
            GREENTWIN_TWIN_STATE_RATE_HZ=str(rate_hz),
            GREENTWIN_TWIN_MODE_WAIT_S="0.2",
            GREENTWIN_TWIN_LOG_LEVEL="WARNING",
        )
        proc = subprocess.Popen([sys.executable, "-m", "services.twin_state"], cwd=ROOT, env=env)
        url = f"http://127.0.0.1:{port}"
        try:
            deadline = time.monotonic() + 30
            while True:
                try:
                    if httpx.get(f"{url}/healthz", timeout=1).status_code == 200:
                        break
                except httpx.HTTPError:
                    pass
                if time.monotonic() > deadline or proc.poll() is not None:
                    raise RuntimeError("the twin did not come up")
                time.sleep(0.2)
            yield Stack(broker, site, url, proc)
        finally:
            proc.terminate()
            proc.wait(20)
            broker.stop()


def hands() -> list[HandAngles]:
    take = read_take(TAKE)
    out = []
    for row in take.angles:
        a = row.copy()
        a[:5] = np.clip(a[:5], 0, 45)
        out.append(HandAngles.from_array(a))
    return out


async def publish_samples(bus: Bus, n: int, hz: float = 50.0, glove: str = "g1") -> dict[int, int]:
    """n samples at hz (looping over the real take); returns seq → t_sense_ns."""
    hs = hands()
    sent: dict[int, int] = {}
    loop = asyncio.get_running_loop()
    start = loop.time()
    for i in range(n):
        t = now_ns()
        s = GloveSample(glove=glove, seq=i + 1, t_sense_ns=t, hand=hs[i % len(hs)], source="replay")
        await bus.publish(GLOVE_SAMPLE, s, glove=glove)
        sent[i + 1] = t
        delay = start + (i + 1) / hz - loop.time()
        if delay > 0:
            await asyncio.sleep(delay)
    return sent
