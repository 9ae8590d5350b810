"""What the hot standby costs a receiving service: every message arrives twice, and the
standby's copy is read, parsed by paho and aiomqtt and discarded at the inbox's door.

    .venv/bin/python benchmarks/standby_cost.py --gloves 40 --seconds 8 --rounds 3

One Mosquitto, the throughput benchmarks' load generator in a process of its own
(`benchmarks/loadgen.py publish`: 50 Hz per glove), and in this process a Bus subscribed
to the samples like the predictor (in order, a trivial handler), by turns with one session
(`standby` off) and with a standby (the same broker under a second address). Per round:
this process's CPU per handled sample with and without, and the difference per discarded
copy; then the inbox's own share, timed alone.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import sys
import tempfile
import time
import timeit
from collections.abc import Mapping
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import aiomqtt

from benchmarks.loadgen import cpu_s
from benchmarks.throughput import SITE, loadgen
from services.stack.broker import MosquittoBroker
from shared import metrics
from shared.mqtt import Bus
from shared.schemas import GloveSample
from shared.settings import BusSettings
from shared.topics import GLOVE_SAMPLE


async def one_run(
    broker: MosquittoBroker, standby: bool, args: argparse.Namespace
) -> dict[str, float]:
    brokers = [f"{broker.host}:{broker.port}"] + ([f"localhost:{broker.port}"] if standby else [])
    s = BusSettings(brokers=brokers, site=SITE, standby=standby, max_age_ms=10_000)
    name = f"cost-{'on' if standby else 'off'}-{time.monotonic_ns()}"
    bus = Bus(name, s, username="predictor", password=broker.passwords["predictor"])
    handled = [0]

    async def on_sample(m: GloveSample, _p: Mapping[str, str]) -> None:
        handled[0] += 1

    bus.subscribe(GLOVE_SAMPLE, on_sample, in_order=True)
    async with bus:
        await bus.wait_connected(10)
        while standby and bus._standby is None:  # noqa: ASYNC110
            await asyncio.sleep(0.05)
        load = asyncio.create_task(
            loadgen(broker, "--gloves", str(args.gloves), "--seconds", str(args.seconds + 2))
        )
        await asyncio.sleep(1.0)  # warm up
        copies = metrics.DROPPED.labels(name, "glove_sample", "standby_copy")
        n0, c0, cpu0, t0 = handled[0], copies._value.get(), cpu_s(), time.monotonic()
        await asyncio.sleep(args.seconds)
        n, c, cpu, t = (
            handled[0] - n0,
            copies._value.get() - c0,
            cpu_s() - cpu0,
            time.monotonic() - t0,
        )
        await load
    return {"handled": n, "copies": c, "cpu_s": cpu, "wall_s": t}


def inbox_alone() -> float:
    """µs for the standby inbox to discard one message (route, count), Message included."""
    bus = Bus("inbox-alone", _settings())
    bus.subscribe(GLOVE_SAMPLE, _nothing, in_order=True)
    inbox = bus._new_inbox(standby=True)
    topic = GLOVE_SAMPLE.topic(SITE, glove="g1")
    payload = b"x" * 300

    def one() -> None:
        inbox.put_nowait(
            aiomqtt.Message(topic, payload, qos=0, retain=False, mid=0, properties=None)
        )

    n = 200_000
    return min(timeit.repeat(one, number=n, repeat=3)) / n * 1e6


def _settings() -> object:
    return BusSettings(brokers=["127.0.0.1:1", "127.0.0.1:2"], site=SITE)


async def _nothing(m: GloveSample, _p: Mapping[str, str]) -> None:
    pass


async def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--gloves", type=int, default=40)
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at start; "
          f"{args.gloves} gloves × 50 Hz", flush=True)  # fmt: skip
    with tempfile.TemporaryDirectory() as d:
        broker = MosquittoBroker(Path(d))
        broker.start()
        try:
            print("| round | standby | samples handled /s | copies discarded /s | "
                  "CPU µs per handled sample | standby's extra CPU µs per copy |")  # fmt: skip
            print("|---|---|---|---|---|---|")
            extra = []
            for r in range(1, args.rounds + 1):
                off = await one_run(broker, False, args)
                on = await one_run(broker, True, args)
                per_off = off["cpu_s"] / off["handled"] * 1e6
                per_on = on["cpu_s"] / on["handled"] * 1e6
                x = (
                    (on["cpu_s"] / on["wall_s"] - off["cpu_s"] / off["wall_s"])
                    / (on["copies"] / on["wall_s"])
                    * 1e6
                )
                extra.append(x)
                for what, row, per in (("off", off, per_off), ("on", on, per_on)):
                    print(f"| {r} | {what} | {row['handled'] / row['wall_s']:,.0f} | "
                          f"{row['copies'] / row['wall_s']:,.0f} | {per:.1f} | "
                          f"{x:.1f} |" if what == "on" else
                          f"| {r} | {what} | {row['handled'] / row['wall_s']:,.0f} | 0 | "
                          f"{per:.1f} | |")  # fmt: skip
        finally:
            broker.stop()
    extra.sort()
    print(f"\nstandby's extra CPU per copy: median {extra[len(extra) // 2]:.1f} µs "
          f"(rounds: {', '.join(f'{x:.1f}' for x in extra)}); the inbox alone (Message, "
          f"route, count): {inbox_alone():.2f} µs; load average at the end "
          f"{os.getloadavg()[0]:.1f}")  # fmt: skip


if __name__ == "__main__":
    asyncio.run(main())
