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
import secrets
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
    mqtt_extra: str = ""  # lines added to every node's mqtt block (benchmarks try settings)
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
            if self.mqtt_extra:
                conf = conf.replace(
                    "  stream_replicas: 3\n", f"  stream_replicas: 3\n  {self.mqtt_extra}\n"
                )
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
        fields: dict[str, object] = {
            "brokers": self.brokers,
            "site": site,
            "protocol": "3.1.1",  # NATS's MQTT is 3.1.1: no message expiry
            "backoff_base_s": 0.2,
            "backoff_cap_s": 1.0,
            "keepalive_s": 5,
            "timeout_s": 5.0,
            # A connect attempt past 1 s is a node still electing its JetStream leaders: try
            # the next; subscriptions at QoS 0 need no JetStream consumer; the data is
            # published on a session of its own, never behind a JetStream write
            # (docs/scaling.md).
            "connect_timeout_s": 1.0,
            "subscribe_qos_max": 0,
            "data_session": True,
            # A second session, subscribed, on another node: promoted at once when the main
            # one's node is lost, even while no node accepts a new session (the default with
            # several brokers; said here because the cluster's failover rests on it).
            "standby": True,
        }
        return BusSettings(**{**fields, **overrides})  # type: ignore[arg-type]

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
            # A node builds its MQTT state (the session manager: lookups of the MQTT streams,
            # its own consumer of retained messages) on its first MQTT connection. Done now,
            # not when clients fail over to it while a killed node's leaders are re-elected.
            user, password = next(iter(self.users.items()))
            while not mqtt_session_ok("127.0.0.1", n.mqtt, user, password):
                if time.monotonic() > end:
                    raise TimeoutError(f"NATS node {n.name}: no MQTT session: {self.log_tail(n)}")
                time.sleep(0.2)

    def leaders(self, via: int) -> dict[str, str]:
        """Which node leads what, as node `via` sees it (its monitoring port, /jsz): "meta"
        (the JetStream meta group) and each MQTT stream by its name less `$MQTT_` ("sess":
        the sessions, which every new MQTT session and subscription waits for)."""
        import json
        import urllib.request

        url = f"http://127.0.0.1:{self.nodes[via].monitor}/jsz?streams=true"
        with urllib.request.urlopen(url, timeout=5) as r:
            j = json.load(r)
        out = {"meta": j.get("meta_cluster", {}).get("leader", "?")}
        for acc in j.get("account_details", []):
            for st in acc.get("stream_detail", []):
                out[st["name"].removeprefix("$MQTT_")] = st.get("cluster", {}).get("leader", "?")
        return out

    def index(self, name: str) -> int:
        return next(i for i, n in enumerate(self.nodes) if n.name == name)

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


def mqtt_session_ok(host: str, port: int, user: str, password: str, timeout: float = 5.0) -> bool:
    """One MQTT 3.1.1 CONNECT (clean session) answered by an accepting CONNACK."""

    def field(b: bytes) -> bytes:
        return len(b).to_bytes(2, "big") + b

    body = field(b"MQTT") + bytes([4, 0xC2]) + (10).to_bytes(2, "big")
    body += field(f"ready-{secrets.token_hex(6)}".encode()) + field(user.encode())
    body += field(password.encode())
    assert len(body) < 128
    try:
        with socket.create_connection((host, port), timeout=timeout) as s:
            s.settimeout(timeout)
            s.sendall(bytes([0x10, len(body)]) + body)
            ack = s.recv(4)
            s.sendall(b"\xe0\x00")  # DISCONNECT
    except OSError:
        return False
    return len(ack) == 4 and ack[0] == 0x20 and ack[3] == 0
