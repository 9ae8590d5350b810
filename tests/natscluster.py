"""A three-node NATS cluster with JetStream and MQTT listeners on loopback (tests, benchmarks).

NATS speaks MQTT 3.1.1 and keeps retained messages, sessions and QoS 1 state in JetStream
streams; with `stream_replicas: 3` they are replicated to every node, so losing one node
loses no retained safety state (docs/scaling.md compares it with RabbitMQ's MQTT plugin).
Each node's config is the shipped one: `nats/node.conf.in` filled in, with the users and
their catalogue permissions beside it (`docgen.nats_authorization`, what `greentwin nats-auth`
writes).
"""

from __future__ import annotations

import re
import shutil
import signal
import socket
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

from services.stack.docgen import nats_authorization
from shared.settings import BusSettings

NATS = shutil.which("nats-server")
TEMPLATE = Path(__file__).resolve().parents[1] / "nats" / "node.conf.in"


def _free_ports(n: int) -> list[int]:
    socks = [socket.socket() for _ in range(n)]
    try:
        for s in socks:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


@dataclass
class NatsNode:
    name: str
    client: int
    cluster: int
    mqtt: int
    monitor: int
    conf: Path
    proc: subprocess.Popen[bytes] | None = None


@dataclass
class NatsCluster:
    """`start()`, `kill(i)` (SIGKILL), `restart(i)`, `stop()`; users are name → password."""

    root: Path
    users: dict[str, str]
    nodes: list[NatsNode] = field(default_factory=list)

    def __post_init__(self) -> None:
        ports = _free_ports(12)
        for i in range(3):
            client, cluster, mqtt, monitor = ports[i * 4 : i * 4 + 4]
            node = NatsNode(f"n{i + 1}", client, cluster, mqtt, monitor, self.root)
            self.nodes.append(node)
        routes = ", ".join(f"nats-route://127.0.0.1:{n.cluster}" for n in self.nodes)
        template = TEMPLATE.read_text()
        for n in self.nodes:
            folder = self.root / n.name
            store = folder / "jetstream"
            store.mkdir(parents=True, exist_ok=True)
            fields = {
                "NAME": n.name,
                "HOST": "127.0.0.1",
                "CLIENT_PORT": str(n.client),
                "CLUSTER_PORT": str(n.cluster),
                "MQTT_PORT": str(n.mqtt),
                "MONITOR_PORT": str(n.monitor),
                "ROUTES": routes,
                "STORE_DIR": str(store),
            }
            conf = template
            for key, value in fields.items():
                conf = conf.replace(f"@{key}@", value)
            assert not re.search(r"@[A-Z_]+@", conf), "a field of nats/node.conf.in is unset"
            n.conf = folder / "node.conf"
            n.conf.write_text(conf)
            auth = folder / "authorization.conf"
            auth.write_text(nats_authorization(self.users))
            auth.chmod(0o600)

    @property
    def brokers(self) -> list[str]:
        return [f"127.0.0.1:{n.mqtt}" for n in self.nodes]

    def bus_settings(self, site: str, **overrides: object) -> BusSettings:
        return BusSettings(
            brokers=self.brokers,
            site=site,
            protocol="3.1.1",  # NATS's MQTT is 3.1.1: no message expiry
            backoff_base_s=0.2,
            backoff_cap_s=1.0,
            keepalive_s=5,
            timeout_s=5.0,
            **overrides,  # type: ignore[arg-type]
        )

    def _spawn(self, n: NatsNode) -> None:
        assert NATS is not None
        with (self.root / f"{n.name}.log").open("ab") as log:  # the child keeps its own fd
            n.proc = subprocess.Popen([NATS, "-c", str(n.conf)], stdout=log, stderr=log)

    def start(self, timeout: float = 30.0) -> None:
        for n in self.nodes:
            self._spawn(n)
        self.wait_ready(timeout)

    def wait_ready(self, timeout: float = 30.0, nodes: list[NatsNode] | None = None) -> None:
        """Until every (given) node answers MQTT and JetStream has a meta leader."""
        import urllib.request

        end = time.monotonic() + timeout
        for n in nodes or [x for x in self.nodes if x.proc is not None]:
            while True:
                try:
                    url = f"http://127.0.0.1:{n.monitor}/healthz?js-enabled-only=true"
                    with urllib.request.urlopen(url, timeout=2) as r:
                        if r.status == 200:
                            break
                except OSError:
                    pass
                if time.monotonic() > end:
                    raise TimeoutError(f"NATS node {n.name} not ready: {self.log_tail(n)}")
                time.sleep(0.2)

    def kill(self, i: int) -> None:
        n = self.nodes[i]
        if n.proc is not None:
            n.proc.send_signal(signal.SIGKILL)
            n.proc.wait()
            n.proc = None

    def restart(self, i: int) -> None:
        self._spawn(self.nodes[i])

    def stop(self) -> None:
        for n in self.nodes:
            if n.proc is not None:
                n.proc.terminate()
        for n in self.nodes:
            if n.proc is not None:
                try:
                    n.proc.wait(10)
                except subprocess.TimeoutExpired:
                    n.proc.kill()
                n.proc = None

    def log_tail(self, n: NatsNode, lines: int = 15) -> str:
        path = self.root / f"{n.name}.log"
        return (
            "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
            if path.exists()
            else ""
        )
