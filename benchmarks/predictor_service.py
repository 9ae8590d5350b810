"""The predictor service under load: G gloves at 50 Hz through a real Mosquitto.

    .venv/bin/python benchmarks/predictor_service.py --gloves 1,100 --shards 1 [--seconds 10]

For each glove count (and shard count) it starts a private broker and the shard processes
(`python -m services.predictor --shard i/n`), publishes every glove at 50 Hz from one process
(real takes of the test fixture, t_sense_ns = send time), and reports: samples sent and
predictions received, the latency from send to prediction received (p50, p99, and p99 of the
last half, to see a backlog growing), and the CPU the predictor processes used (% of one core).
"""

from __future__ import annotations

import argparse
import asyncio
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from services.predictor.settings import DEFAULT_MODEL
from shared.broker import MosquittoBroker
from shared.mqtt import Bus, hold
from shared.recordings import load_recordings
from shared.schemas import GloveSample, HandAngles, Prediction, ServiceStatus, now_ns
from shared.settings import BusSettings
from shared.topics import GLOVE_PREDICTED, GLOVE_SAMPLE, STATUS

ROOT = Path(__file__).resolve().parents[1]
TAKES = [t.angles for t in load_recordings([ROOT / "tests" / "fixtures" / "asl_small"], "dynamic")]


def cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def spawn(broker: MosquittoBroker, shards: int, model: Path) -> list[subprocess.Popen[bytes]]:
    env = {
        **os.environ,
        "GREENTWIN_MQTT_HOST": broker.host,
        "GREENTWIN_MQTT_PORT": str(broker.port),
        "GREENTWIN_MQTT_SITE": "bench",
        "GREENTWIN_PREDICTOR_MQTT_USERNAME": "predictor",
        "GREENTWIN_PREDICTOR_MQTT_PASSWORD": broker.passwords["predictor"],
        "GREENTWIN_PREDICTOR_HORIZON_MS": "20",
        "GREENTWIN_PREDICTOR_LOG_LEVEL": "WARNING",
    }
    out = []
    for i in range(shards):
        cmd = [sys.executable, "-m", "services.predictor", "--shard", f"{i}/{shards}"]
        cmd += ["--model", str(model)]
        out.append(
            subprocess.Popen(
                cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
            )
        )
    return out


async def publish_loop(host: str, port: int, password: str, gloves: int, seconds: float) -> None:
    """The glove side, in its own process so it does not share a core's loop with the
    subscriber that measures."""
    settings = BusSettings(host=host, port=port, site="bench")
    pub = Bus("bench-pub", settings, username="glove_ingest", password=password)
    task = asyncio.create_task(hold(pub))
    await pub.wait_connected()
    t0 = time.monotonic()
    tick = 0
    while time.monotonic() - t0 < seconds:
        for g in range(gloves):
            take = TAKES[g % len(TAKES)]
            s = GloveSample(
                glove=f"g{g}",
                seq=tick,
                t_sense_ns=now_ns(),
                hand=HandAngles.from_array(take[tick % len(take)]),
                source="replay",
            )
            await pub.publish(GLOVE_SAMPLE, s, glove=f"g{g}")
        tick += 1
        await asyncio.sleep(max(0.0, t0 + tick * 0.02 - time.monotonic()))
    print(f"{tick * gloves} {time.monotonic() - t0}", flush=True)
    task.cancel()
    await asyncio.gather(task, return_exceptions=True)


async def drive(
    broker: MosquittoBroker, procs: list[subprocess.Popen[bytes]], gloves: int, seconds: float
) -> dict[str, float]:
    settings = BusSettings(host=broker.host, port=broker.port, site="bench")
    shards = len(procs)
    lat: list[tuple[float, float]] = []
    stages: list[tuple[float, float, float]] = []  # to predictor, inside it, to subscriber
    online: set[str] = set()
    all_online = asyncio.Event()
    want = {"predictor"} if shards == 1 else {f"predictor-{i}of{shards}" for i in range(shards)}

    async def on_pred(msg: Prediction, params: Mapping[str, str]) -> None:
        now = now_ns()
        lat.append((time.monotonic(), (now - msg.t_sense_ns) / 1e6))
        hop = msg.hops[-1]
        stages.append(
            (
                (hop.rx_ns - msg.t_sense_ns) / 1e6,
                (hop.tx_ns - hop.rx_ns) / 1e6,
                (now - hop.tx_ns) / 1e6,
            )
        )

    async def on_status(msg: ServiceStatus, params: Mapping[str, str]) -> None:
        if msg.state == "online":
            online.add(params["service"])
        if want <= online:
            all_online.set()

    pw = broker.passwords
    sub = Bus("bench-sub", settings, username="greentwin_admin", password=pw["greentwin_admin"])
    sub.subscribe(GLOVE_PREDICTED, on_pred, observe=True)
    sub.subscribe(STATUS, on_status)
    task = asyncio.create_task(hold(sub))
    await sub.wait_connected()
    await asyncio.wait_for(all_online.wait(), 60)
    await asyncio.sleep(0.5)
    cpu0 = sum(cpu_s(p.pid) for p in procs)
    t0 = time.monotonic()
    cmd = [sys.executable, __file__, "--publisher", broker.host, str(broker.port)]
    cmd += [pw["glove_ingest"], str(gloves), str(seconds)]
    proc = await asyncio.create_subprocess_exec(*cmd, stdout=asyncio.subprocess.PIPE)
    out, _ = await proc.communicate()
    sent_s, elapsed_s = out.decode().split()
    sent, elapsed = int(sent_s), float(elapsed_s)
    await asyncio.sleep(1.0)
    cpu = sum(cpu_s(p.pid) for p in procs) - cpu0
    task.cancel()
    await asyncio.gather(task, return_exceptions=True)
    ms = np.array([x[1] for x in lat]) if lat else np.array([np.nan])
    half = np.array([x[1] for x in lat if x[0] > t0 + elapsed / 2]) if lat else ms
    st = np.median(np.array(stages), axis=0) if stages else np.full(3, np.nan)
    return {
        "to_pred_ms": float(st[0]),
        "in_pred_ms": float(st[1]),
        "to_sub_ms": float(st[2]),
        "gloves": gloves,
        "shards": shards,
        "rate_hz": sent / elapsed / max(gloves, 1),
        "sent": sent,
        "received": len(lat),
        "p50_ms": float(np.percentile(ms, 50)),
        "p99_ms": float(np.percentile(ms, 99)),
        "p99_last_half_ms": float(np.percentile(half, 99)) if len(half) else float("nan"),
        "cpu_pct": 100 * cpu / (elapsed + 1.0),
    }


def one_run(gloves: int, shards: int, seconds: float, model: Path) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as tmp:
        broker = MosquittoBroker(Path(tmp))
        broker.start()
        procs = spawn(broker, shards, model)
        try:
            return asyncio.run(drive(broker, procs, gloves, seconds))
        finally:
            for p in procs:
                p.send_signal(signal.SIGTERM)
            for p in procs:
                p.wait(10)
            broker.stop()


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--publisher":
        host, port, password, gloves, seconds = sys.argv[2:7]
        asyncio.run(publish_loop(host, int(port), password, int(gloves), float(seconds)))
        return
    ap = argparse.ArgumentParser()
    ap.add_argument("--gloves", default="1,100")
    ap.add_argument("--shards", default="1")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--model", type=Path, default=DEFAULT_MODEL)
    args = ap.parse_args()
    print(f"{'gloves':>6}{'shards':>7}{'Hz/glove':>9}{'sent':>8}{'recv':>8}{'p50 ms':>8}"
          f"{'p99 ms':>8}{'p99 2nd½':>9}{'CPU %':>7}  median ms: to/in/after")  # fmt: skip
    for shards in (int(s) for s in args.shards.split(",")):
        for gloves in (int(g) for g in args.gloves.split(",")):
            r = one_run(gloves, shards, args.seconds, args.model)
            print(f"{r['gloves']:>6}{r['shards']:>7}{r['rate_hz']:>9.1f}{r['sent']:>8}"
                  f"{r['received']:>8}{r['p50_ms']:>8.2f}{r['p99_ms']:>8.2f}"
                  f"{r['p99_last_half_ms']:>9.2f}{r['cpu_pct']:>7.1f}"
                  f"  {r['to_pred_ms']:.2f}/{r['in_pred_ms']:.2f}/{r['to_sub_ms']:.2f}",
                  flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
