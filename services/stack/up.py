"""`greentwin up`: broker, the five services, the greenhouse and Node-RED on one machine."""

from __future__ import annotations

import asyncio
import json
import secrets
import shutil
import time
from collections.abc import Callable, Mapping
from dataclasses import replace
from pathlib import Path
from typing import Literal

from services.stack.plan import SERVICES, StackConfig, plan
from services.stack.supervisor import Say, Supervisor
from shared.broker import REPO_ROOT, SERVICE_USERS, MosquittoBroker, free_port, mosquitto_binary
from shared.embedded_broker import EmbeddedBroker, amqtt_available
from shared.mqtt import Bus
from shared.schemas import ServiceStatus
from shared.settings import BusSettings
from shared.topics import STATUS


def _port(preferred: int) -> int:
    """The preferred port when it is free, else any free one (a system broker may hold 1883)."""
    import socket

    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", preferred))
            return preferred
        except OSError:
            return free_port()


async def wait_online(
    bus: Bus, names: list[str], timeout_s: float, say: Say, failed: Callable[[], list[str]]
) -> set[str]:
    """Until every name is online, the time is up, or a process the supervisor gave up on."""
    online: set[str] = set()
    seen = asyncio.Event()

    async def on_status(msg: ServiceStatus, params: Mapping[str, str]) -> None:
        if msg.state == "online" and msg.service in names and msg.service not in online:
            online.add(msg.service)
            say(f"✓ {msg.service} online")
            seen.set()
        elif msg.state == "offline" and msg.service in online:
            online.discard(msg.service)
            say(f"✗ {msg.service} offline")

    bus.subscribe(STATUS, on_status)
    deadline = time.monotonic() + timeout_s
    async with bus:
        while set(names) - online and time.monotonic() < deadline and not failed():
            seen.clear()
            try:
                await asyncio.wait_for(seen.wait(), min(1.0, max(0.1, deadline - time.monotonic())))
            except TimeoutError:
                continue
    return online


async def up(
    *,
    duration_s: float | None,
    recording: Path | None,
    site: str,
    nodered: bool,
    greenhouse: bool,
    ready_timeout_s: float,
    say: Say,
    broker_kind: str = "auto",
) -> int:
    started = time.monotonic()
    run_dir = REPO_ROOT / ".greentwin" / "run"
    if run_dir.exists():
        shutil.rmtree(run_dir)
    run_dir.mkdir(parents=True)
    broker: MosquittoBroker | EmbeddedBroker
    protocol: Literal["5", "3.1.1"]
    use_mosquitto = broker_kind == "mosquitto" or (
        broker_kind == "auto" and mosquitto_binary() is not None
    )
    if use_mosquitto:
        broker = MosquittoBroker(run_dir / "broker", port=_port(1883))
        broker.start()
        passwords, protocol = broker.passwords, "5"
        say(f"✓ broker: Mosquitto on 127.0.0.1:{broker.port} (log {broker.log})")
    elif amqtt_available():
        broker = EmbeddedBroker(port=_port(1883))
        broker.start()
        # No users or ACLs on the embedded broker: the passwords are only placeholders.
        passwords, protocol = {u: "embedded" for u in SERVICE_USERS}, "3.1.1"
        say(
            f"✓ broker: embedded (amqtt, MQTT 3.1.1, loopback only, no auth) on "
            f"127.0.0.1:{broker.port} — install Mosquitto for anything but a demo"
        )
    else:
        say("✗ no broker: install Mosquitto (./scripts/setup.sh) or `pip install amqtt`")
        return 2
    tokens = {role: secrets.token_urlsafe(18) for role in ("admin", "operator", "viewer")}
    cfg = StackConfig(
        broker_host=broker.host,
        broker_port=broker.port,
        passwords=passwords,
        site=site,
        protocol=protocol,
        twin_port=_port(8080),
        probe_port=_port(9105),
        nodered_port=_port(1880),
        twin_tokens_json=json.dumps({t: r for r, t in tokens.items()}),
        run_dir=run_dir,
        nodered=nodered,
        greenhouse=greenhouse,
    )
    if recording is not None:
        cfg = replace(cfg, recording=recording)
    cfg = replace(cfg, metrics_ports={n: _port(p) for n, p in cfg.metrics_ports.items()})
    procs = plan(cfg)
    say(f"  replaying {cfg.recording} (real recorded hand data)")
    sup = Supervisor(procs, run_dir / "logs", say)
    await sup.start()
    watch = Bus(
        "greentwin-up",
        BusSettings(host=broker.host, port=broker.port, site=site, protocol=protocol),
        username="greentwin_admin",
        password=passwords["greentwin_admin"],
        client_id="greentwin-up",
    )
    names = [p.name for p in procs if p.name in SERVICES or p.name == "greenhouse_sim"]
    if any(p.name == "nodered" for p in procs):
        names.append("nodered")
    online = await wait_online(watch, names, ready_timeout_s, say, sup.given_up)
    missing = sorted(set(names) - online)
    status = 0
    if missing:
        say(
            f"✗ not online after {time.monotonic() - started:.0f} s: {', '.join(missing)} "
            f"(logs in {run_dir / 'logs'})"
        )
        status = 1
    else:
        say(f"✓ all {len(names)} up in {time.monotonic() - started:.1f} s")
    for p in procs:
        if p.url:
            say(f"  {p.name:14} {p.url}")
    say(
        f"  tokens: admin {tokens['admin']}  operator {tokens['operator']}  "
        f"viewer {tokens['viewer']}"
    )
    say(f"  logs: {run_dir / 'logs'}   stop: Ctrl-C")
    try:
        if duration_s is not None:
            await asyncio.sleep(duration_s)
        else:
            await asyncio.Event().wait()
    except asyncio.CancelledError:
        pass
    finally:
        say("… stopping")
        dead = sup.dead()
        await sup.stop()
        broker.stop()
        if dead:
            say(f"✗ had died: {', '.join(dead)}")
            status = status or 1
        say("✓ stopped")
    return status
