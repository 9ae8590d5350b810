"""Sample on MQTT → state pushed on the twin's WebSocket: p50/p99 with 1 and 50 clients.

    .venv/bin/python benchmarks/twin_ws_latency.py [--seconds 10] [--clients 1 50]

The twin runs as its own process (`python -m services.twin_state`); the glove publisher and
all WebSocket clients share this process, so with 50 clients part of the tail is the clients'
own parsing. Baselines: the same samples received by a bare MQTT subscriber (no twin), and the
twin's state received over MQTT (twin/state) instead of the WebSocket.
"""

from __future__ import annotations

import argparse
import asyncio
import re
import sys
from collections.abc import Mapping
from pathlib import Path

import websockets

sys.path.insert(0, str(Path(__file__).resolve().parent))
from twin_harness import VIEWER, Stack, pct, publish_samples, stack

from shared.mqtt import hold
from shared.schemas import GloveSample, TwinState, now_ns
from shared.topics import GLOVE_SAMPLE, TWIN_STATE

_SEQ = re.compile(rb'"real_seq":(\d+)')
_TS = re.compile(rb'"real_t_sense_ns":(\d+)')


class Latencies:
    """Per receiver: sample → first state showing it. States from before the run (the
    retained one, the one a new client starts from) are not counted."""

    def __init__(self) -> None:
        self.t0 = now_ns()
        self.ms: list[float] = []
        self.seqs: set[int] = set()
        self.messages = 0

    def record(self, seq: int, t_sense: int, t_rx: int) -> None:
        if t_sense < self.t0:
            return
        self.messages += 1
        if seq not in self.seqs:  # the first state that showed this sample
            self.seqs.add(seq)
            self.ms.append((t_rx - t_sense) / 1e6)


async def ws_client(url: str, lat: Latencies, ready: asyncio.Event) -> None:
    ws_url = url.replace("http://", "ws://")
    async with websockets.connect(
        f"{ws_url}/api/v1/ws?token={VIEWER}", compression=None, max_size=None
    ) as ws:
        ready.set()
        async for msg in ws:
            t = now_ns()
            data = msg if isinstance(msg, bytes) else msg.encode()
            m, n = _SEQ.search(data), _TS.search(data)
            if m and n:
                lat.record(int(m.group(1)), int(n.group(1)), t)


async def run_ws(st: Stack, clients: int, seconds: float) -> tuple[list[Latencies], int]:
    lats = [Latencies() for _ in range(clients)]
    readies = [asyncio.Event() for _ in range(clients)]
    tasks = [
        asyncio.create_task(ws_client(st.url, lat, r)) for lat, r in zip(lats, readies, strict=True)
    ]
    await asyncio.wait_for(asyncio.gather(*(r.wait() for r in readies)), 30)
    pub = st.bus("bench-glove", "glove_ingest")
    pub_task = asyncio.create_task(hold(pub))
    await pub.wait_connected()
    await asyncio.sleep(0.5)
    n = int(seconds * 50)
    await publish_samples(pub, n)
    await asyncio.sleep(1.0)
    for t in [*tasks, pub_task]:
        t.cancel()
    await asyncio.gather(*tasks, pub_task, return_exceptions=True)
    return lats, n


async def run_mqtt(st: Stack, seconds: float, which: str) -> tuple[Latencies, int]:
    lat = Latencies()
    sub = st.bus("bench-sub", "greentwin_admin")

    async def on_sample(msg: GloveSample, params: Mapping[str, str]) -> None:
        lat.record(msg.seq, msg.t_sense_ns, now_ns())

    async def on_state(msg: TwinState, params: Mapping[str, str]) -> None:
        t = now_ns()
        for h in msg.hands:
            if h.real_seq is not None and h.real_t_sense_ns is not None:
                lat.record(h.real_seq, h.real_t_sense_ns, t)

    if which == "sample":
        sub.subscribe(GLOVE_SAMPLE, on_sample, observe=True)
    else:
        sub.subscribe(TWIN_STATE, on_state, observe=True)
    pub = st.bus("bench-glove", "glove_ingest")
    tasks = [asyncio.create_task(hold(sub)), asyncio.create_task(hold(pub))]
    await sub.wait_connected()
    await pub.wait_connected()
    await asyncio.sleep(0.5)
    n = int(seconds * 50)
    await publish_samples(pub, n)
    await asyncio.sleep(1.0)
    for t in tasks:
        t.cancel()
    await asyncio.gather(*tasks, return_exceptions=True)
    return lat, n


def row(name: str, ms: list[float], shown: float, msgs: float) -> str:
    return (
        f"| {name} | {len(ms)} | {pct(ms, 50):.2f} | {pct(ms, 99):.2f} | {max(ms):.2f} "
        f"| {shown:.1%} | {msgs:.1f} |"
    )


async def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--clients", type=int, nargs="+", default=[1, 50])
    ap.add_argument("--rate", type=float, default=60.0, help="the twin's state_rate_hz")
    args = ap.parse_args()
    print(f"twin state_rate_hz = {args.rate}, glove 50 Hz, {args.seconds} s per row")
    print()
    print("| path | samples timed | p50 ms | p99 ms | max ms | samples shown | msgs/s per client |")
    print("|---|---|---|---|---|---|---|")
    with stack(args.rate) as st:
        lat, n = await run_mqtt(st, args.seconds, "sample")
        print(
            row(
                "baseline: glove/sample → bare MQTT subscriber",
                lat.ms,
                len(lat.seqs) / n,
                lat.messages / args.seconds,
            ),
            flush=True,
        )
        lat, n = await run_mqtt(st, args.seconds, "state")
        print(
            row(
                "glove/sample → twin → twin/state (MQTT)",
                lat.ms,
                len(lat.seqs) / n,
                lat.messages / args.seconds,
            ),
            flush=True,
        )
        for c in args.clients:
            lats, n = await run_ws(st, c, args.seconds)
            allms = [x for lt in lats for x in lt.ms]
            shown = sum(len(lt.seqs) for lt in lats) / (n * c)
            msgs = sum(lt.messages for lt in lats) / c / args.seconds
            print(
                row(f"glove/sample → twin → WebSocket, {c} client(s)", allms, shown, msgs),
                flush=True,
            )


if __name__ == "__main__":
    asyncio.run(main())
