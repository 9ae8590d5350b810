"""A three-node NATS cluster (MQTT + JetStream, stream_replicas 3) losing one node under a
10-glove × 50 Hz stream: how long until the stream flows again, how many samples were lost,
and whether the retained mode and e-stop are intact on the surviving nodes (docs/scaling.md).

    .venv/bin/python benchmarks/cluster_failover.py --trials 5
"""

from __future__ import annotations

import argparse
import asyncio
import os
import secrets
import sys
import tempfile
import time
from collections.abc import Mapping
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from shared.mqtt import Bus
from shared.schemas import EStop, GloveSample, HandAngles, TwinMode, now_ns
from shared.topics import ARM_ESTOP, GLOVE_SAMPLE, TWIN_MODE
from tests.natscluster import NatsCluster

HAND = HandAngles(thumb=10, index=20, middle=30, ring=20, little=10, palm_x=5, palm_y=10)
USERS = ("twin_state", "glove_ingest", "predictor")


def bus(c: NatsCluster, user: str, order: list[int]) -> Bus:
    s = c.bus_settings("bench").model_copy(update={"brokers": [c.brokers[i] for i in order]})
    return Bus(user, s, username=user, password=c.users[user])


async def trial(c: NatsCluster, victim_hint: int) -> tuple[float, int, int, bool]:
    mode = TwinMode(mode="Digital2Real", version=victim_hint + 1, t_ns=now_ns(), by="admin")
    stop = EStop(arm="arm1", engaged=True, by="operator", reason="bench", t_ns=now_ns())
    async with bus(
        c, "twin_state", [victim_hint, (victim_hint + 1) % 3, (victim_hint + 2) % 3]
    ) as t:
        await t.wait_connected(30)
        await t.publish(TWIN_MODE, mode)
        await t.publish(ARM_ESTOP, stop, arm="arm1")
    sent, arrivals = [0], []

    async def on_sample(m: GloveSample, _p: Mapping[str, str]) -> None:
        arrivals.append(time.monotonic())

    sub = bus(c, "predictor", [victim_hint, (victim_hint + 1) % 3, (victim_hint + 2) % 3])
    sub.subscribe(GLOVE_SAMPLE, on_sample, observe=True)
    pub = bus(c, "glove_ingest", [victim_hint, (victim_hint + 2) % 3, (victim_hint + 1) % 3])
    async with sub, pub:
        await asyncio.gather(sub.wait_connected(30), pub.wait_connected(30))

        async def stream() -> None:
            seq = 0
            while True:
                for g in range(10):
                    s = GloveSample(glove=f"g{g}", seq=seq, t_sense_ns=now_ns(), hand=HAND,
                                    source="synthetic")  # fmt: skip
                    if await pub.publish(GLOVE_SAMPLE, s, glove=f"g{g}"):
                        sent[0] += 1
                seq += 1
                await asyncio.sleep(0.02)

        task = asyncio.create_task(stream())
        await asyncio.sleep(2.0)
        victim = next(i for i, n in enumerate(c.nodes) if n.mqtt == sub.broker[1])
        t_kill = time.monotonic()
        n_before, sent_before = len(arrivals), sent[0]
        c.kill(victim)
        while (not arrivals or arrivals[-1] < t_kill + 0.2) and time.monotonic() - t_kill < 90:  # noqa: ASYNC110
            await asyncio.sleep(0.02)
        resumed = arrivals[-1] - t_kill if arrivals and arrivals[-1] > t_kill else float("inf")
        await asyncio.sleep(2.0)
        task.cancel()
        await asyncio.sleep(0.5)
        received, published = len(arrivals) - n_before, sent[0] - sent_before
    got: dict[str, object] = {}

    async def keep(m: TwinMode | EStop, _p: Mapping[str, str]) -> None:
        got[type(m).__name__] = m

    late = bus(c, "predictor", [i for i in range(3) if i != victim])
    late.subscribe(TWIN_MODE, keep)  # type: ignore[arg-type]
    late.subscribe(ARM_ESTOP, keep, arm="arm1")  # type: ignore[arg-type]
    async with late:
        await late.wait_connected(60)
        end = time.monotonic() + 20
        while len(got) < 2 and time.monotonic() < end:  # noqa: ASYNC110
            await asyncio.sleep(0.05)
    intact = got == {"TwinMode": mode, "EStop": stop}
    if not intact:
        print(f"retained after the kill: {got}", flush=True)
    c.restart(victim)
    c.wait_ready(90)
    await asyncio.sleep(3.0)
    return resumed, published, received, intact


async def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=5)
    args = ap.parse_args()
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at start")
    rows = []
    with tempfile.TemporaryDirectory() as d:
        c = NatsCluster(Path(d), {u: secrets.token_hex(8) for u in USERS})
        c.start()
        try:
            for i in range(args.trials):
                rows.append(await trial(c, i % 3))
        finally:
            c.stop()
    print("\n| trial | stream resumed after (s) | published after the kill | received | "
          "lost | mode + e-stop intact |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for i, (resumed, pub, rec, ok) in enumerate(rows, 1):
        print(
            f"| {i} | {resumed:.1f} | {pub} | {rec} | {max(0, pub - rec)} | "
            f"{'yes' if ok else 'NO'} |"
        )
    res = [r[0] for r in rows]
    print(f"\nresume p50 {np.median(res):.1f} s, max {max(res):.1f} s (goal ≤ 5 s); "
          f"load average at the end {os.getloadavg()[0]:.1f}")  # fmt: skip


if __name__ == "__main__":
    asyncio.run(main())
