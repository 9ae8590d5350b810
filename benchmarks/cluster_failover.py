"""A three-node NATS cluster (the shipped nats/ config: MQTT + JetStream, stream_replicas 3, the
catalogue's permissions) losing one node under a 10-glove × 50 Hz stream: when each service's
session is back (timeline: kill → session lost → connect attempts → CONNACK → SUBACK → first
message), how many samples were lost, and whether the retained mode and e-stop are intact.

    .venv/bin/python benchmarks/cluster_failover.py --trials 12

Four clients with the real services' subscriptions and settings (a standby session each,
`--standby off` for none), all first on the node that is killed (glove_ingest: the session
it publishes the stream on, `data_session`; its main session is on a survivor):
glove_ingest, predictor (samples, estimates: QoS 0), twin_state (samples, predictions, arm
states; mode, e-stops, replies, the commander's status: QoS 1 in the catalogue) and the arm
commander's safety session (mode, e-stop). Resumed: for glove_ingest and the two readers of
the stream, the first sample sensed after the kill that they publish / receive; for the arm
commander, its standby's promotion (subscribed already, it receives from then on) or else its
retained e-stop again. An e-stop is published from a survivor just before the kill: how often
each reader of e-stops handled it (once is right). Which JetStream groups the killed node led
is read just before the kill. `--fault stop` freezes the node (SIGSTOP: a hung host, no TCP
reset) instead of killing it.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import secrets
import signal
import sys
import tempfile
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from shared.mqtt import Bus, hold
from shared.schemas import EStop, GloveSample, HandAngles, Message, TwinMode, now_ns
from shared.topics import (
    ARM_ESTOP,
    ARM_REPLY,
    ARM_STATE,
    GLOVE_PREDICTED,
    GLOVE_SAMPLE,
    PROBE_ESTIMATE,
    STATUS,
    TWIN_MODE,
)
from shared.users import SERVICE_USERS
from tests.natscluster import NatsCluster

HAND = HandAngles(thumb=10, index=20, middle=30, ring=20, little=10, palm_x=5, palm_y=10)
GLOVES = 10
CLIENTS = ("glove_ingest", "predictor", "twin_state", "arm_safety")


@dataclass
class Watched:
    name: str
    bus: Bus
    first_after: float | None = None  # first stream / retained message after the kill
    seqs: dict[str, list[int]] = field(default_factory=dict)
    stops: list[tuple[float, str]] = field(default_factory=list)  # (when, reason) handled


def client_settings(args: argparse.Namespace) -> dict[str, object]:
    given = {
        "connect_timeout_s": args.connect_timeout,
        "keepalive_s": args.keepalive,
        "tcp_user_timeout_s": args.tcp_user_timeout,
        "subscribe_qos_max": args.subscribe_qos_max,
        "standby": {"on": True, "off": False}[args.standby],
    }
    return {k: v for k, v in given.items() if v is not None}


def make_bus(c: NatsCluster, user: str, order: list[int], args: argparse.Namespace) -> Bus:
    s = c.bus_settings("bench", **client_settings(args))
    s = s.model_copy(update={"brokers": [c.brokers[i] for i in order]})
    return Bus(user, s, username=user, password=c.users[user])


def after(bus: Bus, t0: float, what: str) -> float | None:
    return next((t - t0 for t, w, _ in bus.timeline if t >= t0 and w == what), None)


def attempts(bus: Bus, t0: float, what: str = "connect") -> int:
    return sum(1 for t, w, _ in bus.timeline if t >= t0 and w == what)


async def trial(c: NatsCluster, v: int, args: argparse.Namespace) -> dict[str, Any]:
    order = [v, (v + 1) % 3, (v + 2) % 3]
    pub_order = [(v + 2) % 3, v, (v + 1) % 3]
    mode = TwinMode(mode="Digital2Real", version=v + 1, t_ns=now_ns(), by="admin")
    stop = EStop(arm="arm1", engaged=True, by="operator", reason="bench", t_ns=now_ns())
    async with make_bus(c, "twin_state", order, args) as t:
        await t.wait_connected(60)
        # Acknowledged (stored on a quorum) before the fault, else "intact" would test nothing.
        end = time.monotonic() + 60
        while not (
            await t.publish(TWIN_MODE, mode) and await t.publish(ARM_ESTOP, stop, arm="arm1")
        ):
            if time.monotonic() > end:
                raise RuntimeError("the retained mode and e-stop were never acknowledged")
            await asyncio.sleep(0.5)
    t_kill = float("inf")
    watched = {
        # Its main session on a survivor, its data session (the stream) on the victim.
        "glove_ingest": Watched("glove_ingest", make_bus(c, "glove_ingest", pub_order, args)),
        "predictor": Watched("predictor", make_bus(c, "predictor", order, args)),
        "twin_state": Watched("twin_state", make_bus(c, "twin_state", order, args)),
        "arm_safety": Watched("arm_safety", make_bus(c, "arm_commander", order, args)),
    }
    retained: dict[str, Message] = {}

    def on_sample(w: Watched) -> Any:
        async def handler(m: GloveSample, _p: Mapping[str, str]) -> None:
            w.seqs.setdefault(m.glove, []).append(m.seq)
            if w.first_after is None and m.t_sense_ns > kill_ns[0]:
                w.first_after = time.monotonic() - t_kill

        return handler

    async def ignore(m: Message, _p: Mapping[str, str]) -> None:
        pass

    async def on_safety(m: Message, _p: Mapping[str, str]) -> None:
        retained[type(m).__name__] = m
        w = watched["arm_safety"]
        if isinstance(m, EStop):
            w.stops.append((time.monotonic(), m.reason))
            if w.first_after is None and time.monotonic() > t_kill:
                w.first_after = time.monotonic() - t_kill

    async def on_twin_stop(m: EStop, _p: Mapping[str, str]) -> None:
        watched["twin_state"].stops.append((time.monotonic(), m.reason))

    kill_ns = [2**63]
    pred, twin, safe = watched["predictor"], watched["twin_state"], watched["arm_safety"]
    pred.bus.subscribe(GLOVE_SAMPLE, on_sample(pred), observe=True)
    pred.bus.subscribe(PROBE_ESTIMATE, ignore, link="edge")
    twin.bus.subscribe(GLOVE_SAMPLE, on_sample(twin), observe=True)
    for spec in (GLOVE_PREDICTED, ARM_STATE, TWIN_MODE, ARM_REPLY):
        twin.bus.subscribe(spec, ignore)  # type: ignore[arg-type]
    twin.bus.subscribe(ARM_ESTOP, on_twin_stop)
    twin.bus.subscribe(STATUS, ignore, service="arm_commander")  # type: ignore[arg-type]
    safe.bus.subscribe(TWIN_MODE, on_safety)  # type: ignore[arg-type]
    safe.bus.subscribe(ARM_ESTOP, on_safety, arm="arm1")  # type: ignore[arg-type]
    # The e-stop at the kill comes from a survivor (twin_state's user may publish it).
    ops = make_bus(c, "twin_state", [(v + 1) % 3, (v + 2) % 3, v], args)
    tasks = [asyncio.create_task(hold(b)) for b in (*(w.bus for w in watched.values()), ops)]
    pub = watched["glove_ingest"].bus
    sent = [0, 0]  # handed on, refused (no session)
    await asyncio.gather(*(w.bus.wait_connected(60) for w in (*watched.values(),)))
    await ops.wait_connected(60)
    standby = args.standby == "on"
    end = time.monotonic() + 30
    while standby and time.monotonic() < end:
        if all(w.bus._standby is not None for w in watched.values()):
            break
        await asyncio.sleep(0.05)

    async def stream() -> None:
        seq = 0
        t0 = time.monotonic()
        while True:
            for g in range(GLOVES):
                s = GloveSample(glove=f"g{g}", seq=seq, t_sense_ns=now_ns(), hand=HAND,
                                source="synthetic")  # fmt: skip
                sent[0 if await pub.publish(GLOVE_SAMPLE, s, glove=f"g{g}") else 1] += 1
            seq += 1
            await asyncio.sleep(max(0.0, t0 + seq * 0.02 - time.monotonic()))

    feeder = asyncio.create_task(stream())
    await asyncio.sleep(2.0)
    led = c.leaders((v + 1) % 3)
    victim_name = c.nodes[v].name
    on_victim = [n for n, w in watched.items() if w.bus.broker[1] == c.nodes[v].mqtt]
    data = pub.data_broker  # where the stream is published (the main session if none)
    if data is not None and data[1] == c.nodes[v].mqtt:
        on_victim.append("glove_ingest")
    sent_before = sent[:]
    counts_before = {n: sum(len(x) for x in w.seqs.values()) for n, w in watched.items()}
    at_kill = EStop(arm="arm1", engaged=True, by="operator", reason=f"kill {v}", t_ns=now_ns())
    acked = asyncio.create_task(ops.publish(ARM_ESTOP, at_kill, arm="arm1"))
    await asyncio.sleep(0)  # handed to the socket; then the node dies
    kill_ns[0] = now_ns()
    t_kill = time.monotonic()
    if args.fault == "kill":
        c.kill(v)
    else:
        proc = c.nodes[v].proc
        assert proc is not None
        proc.send_signal(signal.SIGSTOP)
    end = t_kill + 60
    while time.monotonic() < end:
        # The stream is back when a reader gets a sample sensed after the kill (through the
        # data session, or the main session while the data session reconnects).
        seen = [w.first_after for w in (pred, twin) if w.first_after is not None]
        if seen:
            watched["glove_ingest"].first_after = min(seen)
        promoted = after(safe.bus, t_kill, "promoted")
        if promoted is not None:
            safe.first_after = min(promoted, safe.first_after or promoted)
        if all(watched[n].first_after is not None for n in on_victim):
            break
        await asyncio.sleep(0.02)
    # The e-stop of the kill: a retained publish waits in nats-server for the retained
    # stream's leader (4 s at most) before it is delivered at all.
    end = time.monotonic() + 10
    readers = (watched["twin_state"], safe)
    while time.monotonic() < end and not all(  # noqa: ASYNC110
        any(r == at_kill.reason for _, r in w.stops) for w in readers
    ):
        await asyncio.sleep(0.05)
    await asyncio.sleep(2.0)
    feeder.cancel()
    await asyncio.sleep(0.5)
    published = sent[0] - sent_before[0]
    refused = sent[1] - sent_before[1]
    received = sum(len(x) for x in pred.seqs.values()) - counts_before["predictor"]
    row: dict[str, Any] = {
        "victim": victim_name,
        "led": [k for k, n in led.items() if n == victim_name],
        "on_victim": on_victim,
        "published": published,
        "refused": refused,
        "received": received,
        # Repeated (glove, seq) pairs the predictor's subscriber handled: nothing twice.
        "duplicates": sum(len(x) - len(set(x)) for x in pred.seqs.values()),
        "estop_at_kill": {
            n: [round(t - t_kill, 2) for t, r in watched[n].stops if r == at_kill.reason]
            for n in ("twin_state", "arm_safety")
        },
    }
    for n, w in watched.items():
        pre = "data_" if n == "glove_ingest" and data is not None else ""
        row[n] = {
            "lost": after(w.bus, t_kill, pre + "lost"),
            "attempts": attempts(w.bus, t_kill, pre + "connect"),
            "connack": after(w.bus, t_kill, pre + "connack"),
            "promoted": after(w.bus, t_kill, "promoted"),
            "suback": after(w.bus, t_kill, "suback"),
            "first": w.first_after,
            "timeline": [
                (round(t - t_kill, 2), what, detail[:80])
                for t, what, detail in w.bus.timeline
                if t >= t_kill - 0.1
            ],
        }
    at_kill_stored = await acked  # acknowledged (stored): then it is the retained e-stop
    for task in tasks:
        task.cancel()
    await asyncio.gather(*tasks, return_exceptions=True)
    if args.fault == "stop":
        proc = c.nodes[v].proc
        assert proc is not None
        proc.send_signal(signal.SIGCONT)
        c.kill(v)
    # A newcomer on a surviving node reads the retained mode and e-stop.
    got: dict[str, Message] = {}

    async def keep(m: Message, _p: Mapping[str, str]) -> None:
        got[type(m).__name__] = m

    late = make_bus(c, "arm_commander", [i for i in range(3) if i != v], args)
    late.subscribe(TWIN_MODE, keep)  # type: ignore[arg-type]
    late.subscribe(ARM_ESTOP, keep, arm="arm1")  # type: ignore[arg-type]
    async with late:
        await late.wait_connected(60)
        end = time.monotonic() + 20
        while len(got) < 2 and time.monotonic() < end:  # noqa: ASYNC110
            await asyncio.sleep(0.05)
    row["intact"] = got.get("TwinMode") == mode and got.get("EStop") in (
        (at_kill,) if at_kill_stored else (stop, at_kill)
    )
    if not row["intact"]:
        print(f"retained after the kill: {got}", flush=True)
    c.restart(v)
    c.wait_ready(90)
    await asyncio.sleep(3.0)
    return row


def fmt(x: float | None) -> str:
    return "—" if x is None else f"{x:.2f}"


def handled(at: list[float]) -> str:
    """How often, and when (s after the kill), an e-stop was handled."""
    return f"{len(at)}×" + (f" at {', '.join(f'{t:.2f}' for t in at)}" if at else "")


async def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=10)
    # Left out: the cluster's client settings (tests/natscluster.py, docs/scaling.md).
    ap.add_argument("--connect-timeout", type=float, help="GREENTWIN_MQTT_CONNECT_TIMEOUT_S")
    ap.add_argument("--keepalive", type=int, help="GREENTWIN_MQTT_KEEPALIVE_S")
    ap.add_argument("--tcp-user-timeout", type=float, help="GREENTWIN_MQTT_TCP_USER_TIMEOUT_S")
    ap.add_argument("--subscribe-qos-max", type=int, help="GREENTWIN_MQTT_SUBSCRIBE_QOS_MAX")
    ap.add_argument("--fault", choices=("kill", "stop"), default="kill")
    ap.add_argument(
        "--standby",
        choices=("on", "off"),
        default="on",
        help="GREENTWIN_MQTT_STANDBY (on: the services' default on the cluster)",
    )
    ap.add_argument("--mqtt-extra", default="", help="extra lines for the nodes' mqtt block")
    ap.add_argument("--keep-logs", type=Path, default=None, help="copy the nodes' logs here")
    args = ap.parse_args()
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at start; "
          f"client settings given {client_settings(args)}, "
          f"fault {args.fault}, mqtt extra {args.mqtt_extra!r}", flush=True)  # fmt: skip
    rows = []
    with tempfile.TemporaryDirectory() as d:
        users = {u: secrets.token_hex(8) for u in SERVICE_USERS}
        c = NatsCluster(Path(d), users, mqtt_extra=args.mqtt_extra)
        c.start()
        try:
            # The MQTT streams exist once a first client has connected.
            async with make_bus(c, "twin_state", [0, 1, 2], args) as b:
                await b.wait_connected(60)
            for i in range(args.trials):
                row = await trial(c, i % 3, args)
                rows.append(row)
                print(json.dumps(row), flush=True)
        finally:
            c.stop()
            if args.keep_logs:
                args.keep_logs.mkdir(parents=True, exist_ok=True)
                for n in c.nodes:
                    log = Path(d) / f"{n.name}.log"
                    if log.exists():
                        (args.keep_logs / log.name).write_bytes(log.read_bytes())
    print(
        "\nseconds after the kill: CONNACK (P: its standby promoted) / SUBACK / resumed; "
        "‘—’: its session was on a survivor and never dropped\n"
    )
    print("| trial | killed node led | glove_ingest | predictor | twin_state | arm safety | "
          "published | lost | twice | e-stop at the kill handled: twin; arm (s after the kill) | "
          "mode + e-stop intact |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    resumed: dict[bool, list[float]] = {True: [], False: []}  # by: the victim led $MQTT_sess
    for i, r in enumerate(rows, 1):
        cells = []
        for n in CLIENTS:
            x = r[n]
            back = f"P {fmt(x['promoted'])}" if x["promoted"] is not None else fmt(x["connack"])
            cells.append(f"{back} / {fmt(x['suback'])} / {fmt(x['first'])}"
                         + (f" ({x['attempts']} tries)" if x["attempts"] > 1 else ""))  # fmt: skip
        # A session that never dropped resumed at once; one that dropped and never came back
        # within the minute counts as never.
        firsts = [
            0.0 if r[n]["lost"] is None and n != "glove_ingest" else r[n]["first"]
            if r[n]["first"] is not None else float("inf") for n in CLIENTS
        ]  # fmt: skip
        resumed["sess" in r["led"]].append(max(firsts))
        lost = max(0, r["published"] - r["received"])
        twice = r["duplicates"]
        e = r["estop_at_kill"]
        print(f"| {i} | {', '.join(r['led']) or '—'} | {' | '.join(cells)} | "
              f"{r['published']} (+{r['refused']} refused) | {lost} | {twice} | "
              f"{handled(e['twin_state'])}; {handled(e['arm_safety'])} | "
              f"{'yes' if r['intact'] else 'NO'} |")  # fmt: skip
    intact = sum(r["intact"] for r in rows)
    every = np.array(resumed[True] + resumed[False])
    print(f"\nall four resumed: p50 {np.percentile(every, 50):.2f} s, "
          f"p90 {np.percentile(every, 90):.2f} s, max {every.max():.2f} s (goal ≤ 5 s); "
          f"intact {intact}/{len(rows)}; "
          f"load average at the end {os.getloadavg()[0]:.1f}")  # fmt: skip
    for led, what in ((True, "led $MQTT_sess"), (False, "did not lead $MQTT_sess")):
        if resumed[led]:
            x = np.array(resumed[led])
            print(f"  the killed node {what} ({len(x)} trials): "
                  f"{x.min():.2f}–{x.max():.2f} s, p50 {np.percentile(x, 50):.2f} s")  # fmt: skip


if __name__ == "__main__":
    asyncio.run(main())
