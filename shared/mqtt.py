"""The one MQTT adapter (the only module that imports aiomqtt).

`async with Bus(...) as bus:` is the one way to run a broker session: inside the block one
reconnect loop connects with a retained last will `offline`, publishes a retained `online`,
subscribes to every registered filter in one SUBSCRIBE, runs the on-connect hooks (publishers
of safety state re-assert it) and dispatches decoded messages; on loss it backs off
`uniform(0, min(cap, base·1.5ⁿ))` and starts over. A refused login raises `AuthRefused` out
of the block instead of retrying.

Input is taken in by an `Inbox` (control before data, newest before old, bounded) and checked
before any handler sees it: schema, identity (payload ids equal the topic's), and for sensed
data the age against now (older than `max_age_ms` is dropped, ahead by `max_future_ms` is
refused). Handlers of the safety and control lanes run in their own task, so a slow data
handler never delays an e-stop. Rejections are all counted and logged by sample.

With several brokers (a cluster) the bus keeps a hot standby (`standby`): a second session on
another node, subscribed to the same filters, without a will. While the main session is up
the standby's inbox discards data on receipt and keeps its last seconds of safety and control
messages; when the main session is lost the standby is promoted at once (a cluster node may
accept no new session for seconds), replaying what it kept less what the lost session had
already handled, and the next standby is set up in the background.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import logging
import os
import random
import secrets
import socket
import time
from collections import deque
from collections.abc import AsyncIterator, Awaitable, Callable, Mapping
from dataclasses import dataclass
from dataclasses import field as _field
from types import TracebackType
from typing import Any, Generic, Literal, Self, TypeVar, cast

import aiomqtt
from paho.mqtt import _packet as paho_packet
from paho.mqtt.enums import MQTTProtocolVersion
from paho.mqtt.exception import MalformedPacket
from paho.mqtt.packettypes import PacketTypes
from paho.mqtt.properties import Properties
from pydantic import ValidationError

from shared import metrics
from shared.errors import AuthRefused
from shared.inbox import Inbox, Lane
from shared.logs import LogSampler, event
from shared.schemas import Message, ServiceStatus, now_ns
from shared.settings import BusSettings
from shared.topics import STATUS, TopicSpec

log = logging.getLogger("greentwin.mqtt")
M = TypeVar("M", bound=Message)
Handler = Callable[[M, Mapping[str, str]], Awaitable[None]]
Hook = Callable[[], Awaitable[None]]

# CONNACK reason codes after which retrying cannot help (MQTT 3.1.1: 4, 5; MQTT 5: 0x86..0x8C).
_REFUSED = {4, 5, 134, 135, 138, 140}


def _rc(exc: aiomqtt.MqttError) -> int | None:
    """The reason code of a failed connect or operation (None when there is none); in
    `_REFUSED` the broker refused the login or the client, and retrying will not help."""
    rc = getattr(exc, "rc", None)
    code = rc if isinstance(rc, int) else getattr(rc, "value", None)
    return code if isinstance(code, int) else None


_NODELAY = (socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
# Where a topic matches several subscriptions, the most urgent lane takes it.
_LANE_ORDER: dict[Lane, int] = {"safety": 0, "control": 1, "stream": 2, "data": 3}
# Reasons of a drop that are not events.
_QUIET_DROPS = frozenset({"superseded", "standby_copy", "duplicate"})


class _UnreadProperties:
    """The MQTT 5 properties of a received PUBLISH, parsed only if someone reads them.

    paho parses them for every message (a Properties object: ~45 µs, against 3 µs for the
    rest of the packet, measured here) and nothing of ours reads them; parsing on first
    access keeps what paho would have given."""

    __slots__ = ("_parsed", "_raw")

    def __init__(self, raw: bytes) -> None:
        self._raw = raw
        self._parsed: Properties | None = None

    def _real(self) -> Properties:
        if self._parsed is None:
            props = Properties(PacketTypes.PUBLISH)  # type: ignore[no-untyped-call]
            props.unpack(self._raw)  # type: ignore[no-untyped-call]
            self._parsed = props
        return self._parsed

    def __getattr__(self, name: str) -> Any:
        return getattr(self._real(), name)

    def __repr__(self) -> str:
        return repr(self._real())


_paho_decode_publish = paho_packet.decode_publish


def _decode_publish(header: int, packet: bytes | bytearray, protocol: Any) -> Any:
    """paho's `decode_publish`, with the MQTT 5 properties left unread (`_UnreadProperties`)."""
    if protocol != MQTTProtocolVersion.MQTTv5:
        return _paho_decode_publish(header, packet, protocol)
    try:
        qos = (header & 0x06) >> 1
        pos = 2 + int.from_bytes(packet[0:2], "big")
        topic = bytes(packet[2:pos])
        mid = 0
        if qos > 0:
            mid = int.from_bytes(packet[pos : pos + 2], "big")
            pos += 2
        start, length, shift = pos, 0, 0
        while True:
            byte = packet[pos]
            pos += 1
            length |= (byte & 0x7F) << shift
            shift += 7
            if not byte & 0x80 or shift > 21:
                break
        props = _UnreadProperties(bytes(packet[start : pos + length]))
        payload = bytes(packet[pos + length :])
        if pos + length > len(packet):
            raise IndexError("properties past the end of the packet")
    except IndexError as exc:
        raise MalformedPacket(str(exc)) from exc
    return paho_packet.PublishPacket(
        dup=bool(header & 0x08),
        qos=qos,
        retain=bool(header & 0x01),
        topic=topic,
        mid=mid,
        properties=props,  # type: ignore[arg-type]
        payload=payload,
    )


# paho reads it as `_packet.decode_publish` for every PUBLISH; the process's one MQTT adapter
# is here, so is this.
paho_packet.decode_publish = _decode_publish


def unique_client_id(service: str) -> str:
    """A client id no other process shares (a shared id makes the broker drop one of them)."""
    return f"{service[:40]}-{os.getpid()}-{secrets.token_hex(6)}"


@dataclass(frozen=True)
class _Subscription(Generic[M]):
    spec: TopicSpec[M]
    filter: str
    handler: Handler[M]
    observe: bool
    in_order: bool = False
    on_stale: Handler[M] | None = None


@dataclass
class _Standby:
    """A connected, subscribed session on another broker, held until promoted or retired."""

    client: aiomqtt.Client
    inbox: Inbox
    address: tuple[str, int]
    client_id: str
    stack: contextlib.AsyncExitStack  # its `_entered`, closed by whoever owns it last
    done: asyncio.Event = _field(default_factory=asyncio.Event)  # promoted or retired
    promoted: bool = False

    def alive(self) -> bool:
        return not self.client._disconnected.done()


class Bus:
    """Typed publish and subscribe over one reconnecting MQTT 5 session.

    The status topic is `status/{identity}/{instance}`: `identity` is the broker user name
    (else the service name), which the ACL ties to the credential; `instance` tells processes
    of one service apart (shards). `client_id` is random and published nowhere, so no client
    can take over another's session by reusing its id; unless one is given, every session
    attempt draws a new one (a clustered broker may still be finishing an attempt given up on,
    and would hold or refuse a second one with the same id).
    """

    def __init__(
        self,
        service: str,
        settings: BusSettings,
        *,
        username: str | None = None,
        password: str | None = None,
        client_id: str | None = None,
        instance: str = "main",
        version: str = "",
    ) -> None:
        self.service = service
        self.instance = instance
        self.settings = settings
        self.site = settings.site
        self.identity = username or service
        self._fixed_client_id = client_id
        self.client_id = client_id or unique_client_id(service)
        self._username = username
        self._password = password
        self._version = version
        self._subs: list[_Subscription[Any]] = []
        # topic → (lane, catalogue name): the inbox asks for every message it receives (and
        # for every one a flood supersedes), so the filters are matched once per topic.
        self._routes: dict[str, tuple[Lane | None, str]] = {}
        # topic → the subscriptions it matches, each with the topic's parameters (None: not
        # valid levels): matched and parsed once per topic, not for every message.
        self._handlers: dict[str, list[tuple[_Subscription[Any], dict[str, str] | None]]] = {}
        self._metric_children: dict[tuple[int, str], Any] = {}
        self._topics: dict[tuple[object, ...], str] = {}  # (spec, params…) → its topic, checked
        self._hooks: list[Hook] = []
        self._client: aiomqtt.Client | None = None
        self._inflight: set[asyncio.Task[bool]] = set()
        self._task: asyncio.Task[None] | None = None
        self._owner: asyncio.Task[Any] | None = None
        self._failed = False
        self._logs = LogSampler()
        self.connected = asyncio.Event()
        self.sessions = 0
        self.inbox: Inbox | None = None
        self._addresses = settings.addresses()
        self._at = 0  # which of the addresses the next session tries
        # (monotonic s, event, detail) of the last sessions: connect, connack, suback,
        # first_message, lost — where a failover's time goes (benchmarks/cluster_failover.py).
        self.timeline: deque[tuple[float, str, str]] = deque(maxlen=128)
        self._first_pending = False
        self._data_client: aiomqtt.Client | None = None
        self._data_task: asyncio.Task[None] | None = None
        self._standby: _Standby | None = None
        self._standby_up = asyncio.Event()  # set while `_standby` is a live one
        self._standby_task: asyncio.Task[None] | None = None
        self._standby_on = settings.standby_on()
        # Hashes of the safety and control messages dispatched last, and until when those
        # are dropped when they come again (the promoted standby's copies).
        self._handled: deque[int] = deque(maxlen=settings.inbox_control_max)
        self._dedupe_until = 0.0
        # A standby keeps its safety and control messages this long, and as long after a
        # promotion the copies of what the lost session handled are dropped: longer than a
        # hung node takes to be noticed (keepalive), at least 2 s (a killed one: at once).
        self._keep_s = max(2.0, 2.0 * settings.keepalive_s + 1.0)
        self._drops: dict[tuple[str, str], Any] = {}

    @property
    def broker(self) -> tuple[str, int]:
        """The broker this bus is (or will next be) connected to."""
        return self._addresses[self._at]

    @property
    def data_broker(self) -> tuple[str, int] | None:
        """Where the data publish session is connected (`data_session`), else None."""
        client = self._data_client
        return None if client is None else (client._hostname, client._port)

    # -- registration -------------------------------------------------------------------
    def subscribe(
        self,
        spec: TopicSpec[M],
        handler: Handler[M],
        *,
        site: str | None = None,
        observe: bool = False,
        in_order: bool = False,
        on_stale: Handler[M] | None = None,
        **params: str,
    ) -> str:
        """Register a handler; it is (re)subscribed on every connect.

        `observe=True` is for observers that act on nothing (the latency probe, recorders,
        tests): they see every data message in order, through a bounded FIFO, however old.
        `in_order=True` is for a handler that needs every sample of a stream, not only the
        newest (the predictor's window): every data message in order through the same bounded
        FIFO, checked like any other; a stale one goes to `on_stale` when given (history that
        must not be acted on: it is counted as stale either way), else it is dropped.
        """
        topic_filter = spec.filter(site or self.site, **params)
        self._subs.append(_Subscription(spec, topic_filter, handler, observe, in_order, on_stale))
        self._routes.clear()
        self._handlers.clear()
        client = self._client
        if client is not None and self.connected.is_set():
            # Registered while connected: subscribe now (registrations made before the
            # session starts go out together in its one SUBSCRIBE).
            self._spawn(self._subscribe_late(client, topic_filter, spec.qos))
        if self._standby is not None:
            self._spawn(self._subscribe_late(self._standby.client, topic_filter, spec.qos))
        return topic_filter

    def unsubscribe(self, topic_filter: str) -> None:
        """Stop handling (and receiving) a filter registered with `subscribe`."""
        self._subs = [x for x in self._subs if x.filter != topic_filter]
        self._routes.clear()
        self._handlers.clear()
        client = self._client
        if client is not None and self.connected.is_set():
            self._spawn(self._unsubscribe_late(client, topic_filter))
        if self._standby is not None:
            self._spawn(self._unsubscribe_late(self._standby.client, topic_filter))

    def on_connect(self, hook: Hook) -> None:
        """Run `hook` after every (re)connect and subscribe: re-publish safety state. When
        the session is already up, it runs now too."""
        self._hooks.append(hook)
        if self.connected.is_set():
            self._spawn(hook())

    # -- publishing ---------------------------------------------------------------------
    async def publish(self, spec: TopicSpec[M], payload: M, **params: str) -> bool:
        """Publish a model on its topic with the catalogue's QoS, retain and expiry.

        Waits for the broker's acknowledgement at QoS 1. Returns False (and counts it) when
        there is no session: a 50 Hz stream does not queue up while the broker is away.
        """
        if not isinstance(payload, spec.model):
            raise TypeError(f"{spec.name} carries {spec.model.__name__}, not {type(payload)}")
        return await self.publish_raw(spec, payload.to_json(), **params)

    def publish_soon(self, spec: TopicSpec[M], payload: M, **params: str) -> bool:
        """Publish without waiting: for handlers and control loops that must not block on
        the network. At most `publish_inflight_max` wait for their acknowledgement; past that
        the message is dropped and counted. False when it was not handed on."""
        if not isinstance(payload, spec.model):
            raise TypeError(f"{spec.name} carries {spec.model.__name__}, not {type(payload)}")
        if not self.connected.is_set():
            metrics.DROPPED.labels(self.service, spec.name, "disconnected").inc()
            return False
        if len(self._inflight) >= self.settings.publish_inflight_max:
            metrics.DROPPED.labels(self.service, spec.name, "inflight_full").inc()
            return False
        self._spawn(self.publish_raw(spec, payload.to_json(), **params))
        return True

    async def publish_raw(self, spec: TopicSpec[Any], data: bytes, **params: str) -> bool:
        """Publish bytes on a catalogue topic (benchmarks, fault-injection tests)."""
        key = (spec.name, *params.items()) if len(params) < 3 else None
        topic = self._topics.get(key) if key is not None else None
        if topic is None:
            topic = spec.topic(self.site, **params)  # checks every level
            if key is not None:
                if len(self._topics) >= 4 * self.settings.inbox_data_topics_max:
                    self._topics.clear()
                self._topics[key] = topic
        client = self._client
        if client is None or not self.connected.is_set():
            metrics.DROPPED.labels(self.service, spec.name, "disconnected").inc()
            return False
        if spec.qos == 0 and not spec.retain and self._data_client is not None:
            client = self._data_client  # never behind a publish the broker stores first
        props = _props(spec.expiry_s) if self.settings.protocol == "5" else None
        if spec.qos == 0:
            return self._publish_qos0(client, spec, topic, data, props)
        try:
            await client.publish(
                topic,
                data,
                qos=spec.qos,
                retain=spec.retain,
                properties=props,
                timeout=self.settings.timeout_s,
            )
        except aiomqtt.MqttError as exc:
            metrics.DROPPED.labels(self.service, spec.name, "publish_failed").inc()
            self._sampled(logging.WARNING, "publish_failed", spec.name, topic=topic, error=str(exc))
            return False
        finally:
            _raise_if_cancelling()
        self._child(metrics.PUBLISHED, spec.name).inc()
        return True

    def _publish_qos0(
        self,
        client: aiomqtt.Client,
        spec: TopicSpec[Any],
        topic: str,
        data: bytes,
        props: Properties | None,
    ) -> bool:
        """QoS 0 goes to paho's queue and on: nothing ever acknowledges it, and aiomqtt's
        wait for the socket write (an event and a task per message, ~100 µs) bought nothing
        but a stall of the stream on a dead socket. The queue is bounded: past
        `publish_inflight_max`·4 packets not yet written the message is dropped, counted."""
        paho = client._client
        if len(paho._out_packet) >= self.settings.publish_inflight_max * 4:
            metrics.DROPPED.labels(self.service, spec.name, "queue_full").inc()
            return False
        info = paho.publish(topic, data, qos=0, retain=spec.retain, properties=props)
        if info.rc != 0:  # MQTT_ERR_SUCCESS; NO_CONN when the socket just went
            metrics.DROPPED.labels(self.service, spec.name, "publish_failed").inc()
            self._sampled(logging.WARNING, "publish_failed", spec.name, topic=topic, rc=info.rc)
            return False
        self._child(metrics.PUBLISHED, spec.name).inc()
        return True

    def _spawn(self, coro: Awaitable[Any]) -> None:
        task: asyncio.Task[Any] = asyncio.ensure_future(coro)
        self._inflight.add(task)
        task.add_done_callback(self._inflight.discard)

    # -- running ------------------------------------------------------------------------
    async def __aenter__(self) -> Self:
        if self._task is not None:
            raise RuntimeError("a Bus runs once")
        self._owner = asyncio.current_task()
        self._task = asyncio.create_task(self._run(), name=f"{self.service}.mqtt")
        self._task.add_done_callback(self._on_run_done)
        if self.settings.data_session:
            self._data_task = asyncio.create_task(self._run_data(), name=f"{self.service}.pub")
        if self._standby_on:
            self._standby_task = asyncio.create_task(
                self._run_standby(), name=f"{self.service}.standby"
            )
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        task = self._task
        assert task is not None
        for side in (self._data_task, self._standby_task):
            if side is not None:
                side.cancel()
                await asyncio.wait({side}, timeout=2.0)
        while not task.done():
            # Again if need be: Python 3.11's wait_for can swallow a cancel (see below).
            task.cancel()
            await asyncio.wait({task}, timeout=2.0)
        for t in list(self._inflight):
            t.cancel()
        if self._failed and task.exception() is not None:
            # The session loop ended the block (a refused login): say why, not "cancelled".
            owner = self._owner
            if owner is not None:
                owner.uncancel()
            raise cast(BaseException, task.exception())

    def _on_run_done(self, task: asyncio.Task[None]) -> None:
        if task.cancelled() or task.exception() is None:
            return
        self._failed = True
        if self._owner is not None and not self._owner.done():
            self._owner.cancel()

    async def wait_connected(self, timeout: float = 10.0) -> None:
        await asyncio.wait_for(self.connected.wait(), timeout)

    async def _run(self) -> None:
        """Connect, subscribe and dispatch until cancelled, reconnecting with backoff."""
        attempt = 0
        while True:
            _raise_if_cancelling()
            sessions_before = self.sessions
            standby = self._take_standby()
            try:
                if standby is not None:
                    await self._promoted(standby)
                else:
                    await self._session()
            except aiomqtt.MqttCodeError as exc:
                self._mark("lost", str(exc))
                self._check_refused(exc)
                event(log, logging.WARNING, "mqtt_session_lost", error=str(exc))
            except aiomqtt.MqttError as exc:
                self._mark("lost", str(exc))
                event(log, logging.WARNING, "mqtt_session_lost", error=str(exc))
            finally:
                self._client = None
                self.connected.clear()
                metrics.CONNECTED.labels(self.service).set(0)
            if self.sessions > sessions_before:
                attempt = 0  # the link was up: start the backoff over
            if self._standby is not None and self._standby.alive():
                continue  # promoted at once
            # Fail over: the next broker of the cluster at once; back off only once every
            # broker has been tried.
            self._at = (self._at + 1) % len(self._addresses)
            if len(self._addresses) > 1 and (self._at != 0 or attempt == 0):
                delay = random.uniform(0, self.settings.backoff_base_s / 5)
            else:
                delay = self._backoff_s(attempt)
                attempt += 1
            event(log, logging.INFO, "mqtt_reconnect_in", delay_s=round(delay, 3))
            _raise_if_cancelling()
            await asyncio.sleep(delay)

    def _new_inbox(self, standby: bool = False) -> Inbox:
        s = self.settings
        return Inbox(
            self._route,
            control_max=s.inbox_control_max,
            data_topics_max=s.inbox_data_topics_max,
            stream_max=s.inbox_stream_max,
            on_drop=self._dropped_on_receipt,
            standby=standby,
            keep_s=self._keep_s,
        )

    def _route(self, topic: str) -> Lane | None:
        return self._route_of(topic)[0]

    def _route_of(self, topic: str) -> tuple[Lane | None, str]:
        got = self._routes.get(topic)
        if got is not None:
            return got
        best: Lane | None = None
        name = "unknown"
        t = aiomqtt.Topic(topic)
        for sub in self._subs:
            if t.matches(sub.filter):
                every = sub.observe or sub.in_order
                lane: Lane = "stream" if every and sub.spec.lane == "data" else sub.spec.lane
                if best is None or _LANE_ORDER[lane] < _LANE_ORDER[best]:
                    best, name = lane, sub.spec.name
        if len(self._routes) >= 2 * self.settings.inbox_data_topics_max:
            self._routes.clear()  # topics come from the broker: bound what is remembered
        self._routes[topic] = (best, name)
        return best, name

    def _dropped_on_receipt(self, topic: str, reason: str) -> None:
        name = self._route_of(topic)[1]
        child = self._drops.get((name, reason))
        if child is None:  # looked up once: a standby counts every message it discards
            child = self._drops[name, reason] = metrics.DROPPED.labels(self.service, name, reason)
        child.inc()
        if reason not in _QUIET_DROPS:  # latest-wins and the standby are the design
            self._sampled(logging.WARNING, "message_dropped", name, reason, topic=topic)

    def _mark(self, what: str, detail: str = "") -> None:
        self.timeline.append((time.monotonic(), what, detail))

    def _socket_options(self) -> list[tuple[int, int, int]]:
        """No Nagle; TCP keepalive after keepalive_s idle and a user timeout, so a broker
        that vanished without a reset (a dead host, a cut link) is noticed in seconds."""
        s = self.settings
        opts = [_NODELAY, (socket.SOL_SOCKET, socket.SO_KEEPALIVE, 1)]
        for name, value in (
            ("TCP_KEEPIDLE", s.keepalive_s),
            ("TCP_KEEPINTVL", max(1, s.keepalive_s // 3)),
            ("TCP_KEEPCNT", 3),
            ("TCP_USER_TIMEOUT", int(s.tcp_user_timeout_s * 1000)),
        ):
            option = getattr(socket, name, None)  # Linux; not every platform has them all
            if option is not None and value > 0:
                opts.append((socket.IPPROTO_TCP, option, value))
        return opts

    def _new_client(
        self,
        host: str,
        port: int,
        client_id: str,
        will: aiomqtt.Will | None,
        inbox: Inbox | None,
    ) -> aiomqtt.Client:
        s = self.settings
        client = aiomqtt.Client(
            host,
            port,
            username=self._username,
            password=self._password,
            identifier=client_id,
            protocol=aiomqtt.ProtocolVersion.V5
            if s.protocol == "5"
            else aiomqtt.ProtocolVersion.V311,
            will=will,
            keepalive=s.keepalive_s,
            # aiomqtt's default timeout bounds the CONNACK (and our one SUBSCRIBE); publishes
            # pass their own (timeout_s), so a short connect timeout for fast failover does
            # not shorten the wait for a QoS 1 acknowledgement.
            timeout=s.connect_timeout_s,
            socket_options=self._socket_options(),
            tls_params=aiomqtt.TLSParameters(ca_certs=str(s.ca_file) if s.ca_file else None)
            if s.tls
            else None,
            # aiomqtt builds its queue with this; ours is bounded and prioritized.
            queue_type=None
            if inbox is None
            else cast("type[asyncio.Queue[aiomqtt.Message]]", lambda maxsize=0: inbox),
            max_queued_outgoing_messages=s.publish_inflight_max * 4,
        )
        client._client.connect_timeout = s.connect_timeout_s  # the TCP connect
        # paho logs every packet at DEBUG through aiomqtt's logger: ~10 µs a message even when
        # nobody listens (the level check is paid per call). Our own events say what matters.
        client._client.disable_logger()
        return client

    async def _session(self) -> None:
        host, port = self.broker
        inbox = self._new_inbox()
        if self._fixed_client_id is not None:
            self.client_id = self._fixed_client_id  # not a promoted standby's
        elif self.timeline:
            self.client_id = unique_client_id(self.service)
        will = aiomqtt.Will(
            STATUS.topic(self.site, service=self.identity, instance=self.instance),
            self._status("offline").to_json(),
            qos=STATUS.qos,
            retain=True,
        )
        client = self._new_client(host, port, self.client_id, will, inbox)
        self._mark("connect", f"{host}:{port}")
        async with _entered(client):
            self._mark("connack", f"{host}:{port}")
            filters = self._filters()
            if filters:
                _check_granted(filters, await client.subscribe(filters))
                self._mark("suback", f"{len(filters)} filters")
            await self._serve(client, inbox)

    async def _promoted(self, standby: _Standby) -> None:
        """The standby as the session: already subscribed, so nothing waits for the broker."""
        self._at = self._addresses.index(standby.address)
        self.client_id = standby.client_id
        replayed = standby.inbox.promote()
        self._dedupe_until = time.monotonic() + self._keep_s
        self._mark("promoted", f"{standby.address[0]}:{standby.address[1]}")
        event(log, logging.WARNING, "mqtt_standby_promoted", replayed=replayed)
        async with standby.stack:
            await self._serve(standby.client, standby.inbox, promoted=True)

    def _take_standby(self) -> _Standby | None:
        """The standby, for `_run` to promote, when there is a live one."""
        standby = self._standby
        if standby is None or not standby.alive():
            return None
        self._standby = None
        self._standby_up.clear()
        standby.promoted = True
        standby.done.set()  # its task sets up the next one
        return standby

    async def _serve(self, client: aiomqtt.Client, inbox: Inbox, promoted: bool = False) -> None:
        """Dispatch a connected, subscribed session's messages until it is lost."""
        host, port = self.broker
        self._client = client
        self.inbox = inbox
        if self.sessions:
            metrics.RECONNECTS.labels(self.service).inc()
        self.sessions += 1
        self._first_pending = True
        self.connected.set()
        metrics.CONNECTED.labels(self.service).set(1)
        if promoted:
            self._spawn(self._settle_promoted(client))
        else:
            # Not awaited: at QoS 1 a cluster node electing its JetStream leaders may take
            # seconds to acknowledge, and the messages already flowing must not wait for it.
            self.publish_soon(
                STATUS, self._status("online"), service=self.identity, instance=self.instance
            )
        if self._gave_up_on_attempts():
            self._spawn(self._say_online_again(client))
        event(
            log,
            logging.INFO,
            "mqtt_connected",
            host=host,
            port=port,
            client_id=self.client_id,
            instance=self.instance,
            subscriptions=[f for f, _ in self._filters()],
        )
        standby = self._standby
        if standby is not None and standby.address == (host, port):
            standby.done.set()  # retired: a standby on the main session's node guards nothing
        for hook in [] if promoted else self._hooks:
            self._spawn(hook())
        try:
            async with asyncio.TaskGroup() as tg:
                tg.create_task(self._drain_data(inbox), name=f"{self.service}.data")
                _raise_if_cancelling()
                # aiomqtt's iterator serves the inbox's safety and control lanes and
                # raises when the session drops, which ends the data task too.
                async for message in client.messages:
                    topic = str(message.topic)
                    if not (self._standby_on and self._handled_before(topic, message)):
                        await self._dispatch(topic, message)
                    _raise_if_cancelling()
        except* aiomqtt.MqttError as group:
            raise group.exceptions[0] from None
        except* asyncio.CancelledError:
            # Graceful stop: say offline ourselves (the will fires only on a lost link).
            await asyncio.shield(self._say_offline(client))
            raise asyncio.CancelledError from None

    def _handled_before(self, topic: str, message: aiomqtt.Message) -> bool:
        """Whether this safety or control message was dispatched already: just after a
        promotion, the standby's copy of one that the lost session handled. Else it is
        remembered as handled."""
        key = hash((topic, message.payload))
        if time.monotonic() < self._dedupe_until and key in self._handled:
            self._dropped_on_receipt(topic, "duplicate")
            return True
        self._handled.append(key)
        return False

    def _filters(self) -> list[tuple[str, int]]:
        return list(dict.fromkeys((x.filter, self._sub_qos(x.spec)) for x in self._subs))

    async def _run_standby(self) -> None:
        """The hot standby (`standby`): a session on another broker than the main one's,
        subscribed to the same filters, without a will, its inbox holding (`Inbox.promote`).
        Set up once the main session is, again after every promotion or loss, with backoff."""
        attempt = 0
        while True:
            await self.connected.wait()
            host, port = self._standby_address(attempt)
            inbox = self._new_inbox(standby=True)
            client_id = unique_client_id(self.service)
            client = self._new_client(host, port, client_id, None, inbox)
            stack = contextlib.AsyncExitStack()
            standby: _Standby | None = None
            lost = True
            self._mark("standby_connect", f"{host}:{port}")
            entering = asyncio.ensure_future(stack.enter_async_context(_entered(client)))
            try:
                try:
                    await asyncio.shield(entering)
                except asyncio.CancelledError:
                    # Stopped mid-attempt (it often is: a standby retries on dead nodes):
                    # paho's connect thread would register its socket after `_entered`
                    # closed it. Let the attempt end first, briefly.
                    await asyncio.wait({entering}, timeout=1.5)
                    if entering.done() and not entering.cancelled():
                        entering.exception()
                    raise
                filters = self._filters()
                if filters:
                    _check_granted(filters, await client.subscribe(filters))
                standby = self._standby = _Standby(client, inbox, (host, port), client_id, stack)
                self._standby_up.set()
                self._mark("standby_ready", f"{host}:{port}")
                now = self._filters()  # (un)registered meanwhile
                for f, qos in set(now) - set(filters):
                    self._spawn(self._subscribe_late(client, f, qos))
                for f in {f for f, _ in filters} - {f for f, _ in now}:
                    self._spawn(self._unsubscribe_late(client, f))
                if self.broker == (host, port):
                    standby.done.set()  # the main session moved here meanwhile
                done = asyncio.ensure_future(standby.done.wait())
                try:
                    waits: set[asyncio.Future[Any]] = {done, client._disconnected}
                    await asyncio.wait(waits, return_when=asyncio.FIRST_COMPLETED)
                finally:
                    done.cancel()
                lost = not standby.promoted and not standby.alive()
                if lost:
                    self._mark("standby_lost", "disconnected")
            except aiomqtt.MqttError as exc:
                self._mark("standby_lost", str(exc))
                if _rc(exc) in _REFUSED:
                    event(log, logging.ERROR, "mqtt_standby_refused", error=str(exc))
                    return  # the main session will say why, if it is refused too
            finally:
                if self._standby is standby:
                    self._standby = None
                    self._standby_up.clear()
                if standby is None or not standby.promoted:
                    with contextlib.suppress(Exception):
                        await stack.aclose()
            if not lost:
                attempt = 0  # promoted or retired: the next one at once
                continue
            attempt += 1
            await asyncio.sleep(self._backoff_s(attempt))

    def _standby_address(self, attempt: int) -> tuple[str, int]:
        """Not the main session's broker; from two after it on (the data session starts on
        the next one), the data session's last, so that one node lost takes one session."""
        n = len(self._addresses)
        others = [self._addresses[(self._at + 2 + k) % n] for k in range(n)]
        others = [a for a in dict.fromkeys(others) if a != self.broker]
        others.sort(key=lambda a: a == self.data_broker)
        return others[attempt % len(others)]

    async def _run_data(self) -> None:
        """The data publish session (`data_session`): QoS 0, not retained messages only, no
        subscriptions, no will. A broker that stores retained and QoS 1 messages before it
        reads on (nats-server: a JetStream write, seconds while a killed node's leaders are
        re-elected) would otherwise hold a glove's samples behind the service's own status.
        It starts one broker after the main session's, so one node lost takes one of them."""
        n = len(self._addresses)
        at = (self._at + 1) % n
        attempt = 0
        while True:
            host, port = self._addresses[at]
            client = self._new_client(host, port, unique_client_id(self.service), None, None)
            self._mark("data_connect", f"{host}:{port}")
            try:
                async with _entered(client):
                    self._mark("data_connack", f"{host}:{port}")
                    self._data_client = client
                    attempt = 0
                    async for _ in client.messages:  # none; raises when the session drops
                        pass
            except aiomqtt.MqttCodeError as exc:
                self._mark("data_lost", str(exc))
                if _rc(exc) in _REFUSED:
                    event(log, logging.ERROR, "mqtt_data_session_refused", error=str(exc))
                    return  # the main session carries everything
            except aiomqtt.MqttError as exc:
                self._mark("data_lost", str(exc))
            finally:
                self._data_client = None
            at = (at + 1) % n
            if at == (self._at + 1) % n:
                attempt += 1
            await asyncio.sleep(
                self._backoff_s(attempt) if attempt else self.settings.backoff_base_s / 5
            )

    def _backoff_s(self, attempt: int) -> float:
        """Full-jitter exponential backoff: uniform in [0, min(cap, base · 1.5^attempt)]."""
        s = self.settings
        return random.uniform(0, min(s.backoff_cap_s, s.backoff_base_s * 1.5**attempt))

    def _sub_qos(self, spec: TopicSpec[Any]) -> int:
        return min(spec.qos, self.settings.subscribe_qos_max)

    def _gave_up_on_attempts(self) -> bool:
        """Whether a connect attempt since the last working session timed out."""
        for _, what, detail in reversed(self.timeline):
            if what == "first_message":
                return False
            if what == "lost" and "timed out" in detail:
                return True
        return False

    async def _settle_promoted(self, client: aiomqtt.Client) -> None:
        """What a connect does (`online`, the on-connect hooks), for a promoted standby once
        the next standby is up: a session can be made again, so the cluster's leaders are
        back. Earlier, nats-server would store a retained or QoS 1 publish through a dead
        leader, hold the session's reads for 4 s or more and then close it
        (docs/scaling.md). Then `online` once more, for a will that a live node fires late."""
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(self._standby_up.wait(), 15.0)
        if self._client is not client or not self.connected.is_set():
            return
        self.publish_soon(
            STATUS, self._status("online"), service=self.identity, instance=self.instance
        )
        for hook in self._hooks:
            self._spawn(hook())
        await self._say_online_again(client)

    async def _say_online_again(self, client: aiomqtt.Client) -> None:
        """A broker may finish a CONNECT that we gave up on and, finding the socket closed,
        fire its will (`offline`, retained) after our `online`: say it again once that
        window has passed. Receivers also ignore a status older than one they have."""
        await asyncio.sleep(self.settings.connect_timeout_s + 5.0)
        if self._client is client and self.connected.is_set():
            await self.publish(
                STATUS, self._status("online"), service=self.identity, instance=self.instance
            )

    async def _drain_data(self, inbox: Inbox) -> None:
        while True:
            message = await inbox.get_data()
            await self._dispatch(str(message.topic), message)
            _raise_if_cancelling()

    async def _subscribe_late(self, client: aiomqtt.Client, topic_filter: str, qos: int) -> None:
        qos = min(qos, self.settings.subscribe_qos_max)
        with contextlib.suppress(aiomqtt.MqttError):
            granted = await client.subscribe(topic_filter, qos=qos, timeout=self.settings.timeout_s)
            try:
                _check_granted([(topic_filter, qos)], granted)
            except aiomqtt.MqttError as exc:
                # Deaf to this filter until the next session: say so (a node electing its
                # leaders, or a permission the broker does not give this user).
                event(log, logging.WARNING, "mqtt_subscription_refused", error=str(exc))

    async def _unsubscribe_late(self, client: aiomqtt.Client, topic_filter: str) -> None:
        with contextlib.suppress(aiomqtt.MqttError):
            await client.unsubscribe(topic_filter, timeout=self.settings.timeout_s)

    async def _say_offline(self, client: aiomqtt.Client) -> None:
        with contextlib.suppress(aiomqtt.MqttError):
            await client.publish(
                STATUS.topic(self.site, service=self.identity, instance=self.instance),
                self._status("offline").to_json(),
                qos=1,
                retain=True,
                timeout=1.0,
            )

    def _check_refused(self, exc: aiomqtt.MqttCodeError) -> None:
        code = _rc(exc)
        if code in _REFUSED:
            event(
                log,
                logging.ERROR,
                "mqtt_refused",
                host=self.broker[0],
                port=self.broker[1],
                code=code,
                reason=str(exc),
            )
            raise AuthRefused(self.service, self.broker[0], self.broker[1], str(exc))

    def _handlers_of(
        self, topic: str, t: aiomqtt.Topic
    ) -> list[tuple[_Subscription[Any], dict[str, str] | None]]:
        got = self._handlers.get(topic)
        if got is None:
            got = [(sub, sub.spec.parse(topic)) for sub in self._subs if t.matches(sub.filter)]
            if len(self._handlers) >= 2 * self.settings.inbox_data_topics_max:
                self._handlers.clear()  # topics come from the broker: bound what is remembered
            self._handlers[topic] = got
        return got

    async def _dispatch(self, topic: str, message: aiomqtt.Message) -> None:
        if self._first_pending:
            self._first_pending = False
            self._mark("first_message", topic)
        raw = message.payload
        data = raw if isinstance(raw, bytes | bytearray) else str(raw).encode()
        for sub, parsed in self._handlers_of(topic, message.topic):
            if parsed is None:
                self._reject(sub.spec, topic, "bad_topic", "topic levels not valid")
                continue
            params = dict(parsed)  # a handler may keep or change it
            try:
                payload = sub.spec.model.model_validate_json(data)
            except ValidationError as exc:
                reason = "bad_json" if _is_json_error(exc) else "schema"
                self._reject(sub.spec, topic, reason, _first_error(exc))
                continue
            refusal = self._check(sub, payload, params)
            if refusal is not None:
                reason, detail = refusal
                if reason == "stale":
                    metrics.DROPPED.labels(self.service, sub.spec.name, "stale").inc()
                    self._sampled(logging.INFO, "stale_dropped", sub.spec.name, detail=detail)
                    if sub.on_stale is not None:
                        await self._call(sub.on_stale, payload, params, topic, sub.spec.name)
                else:
                    self._reject(sub.spec, topic, reason, detail)
                continue
            self._child(metrics.RECEIVED, sub.spec.name).inc()
            await self._call(sub.handler, payload, params, topic, sub.spec.name)

    async def _call(
        self, handler: Handler[Any], payload: Any, params: Mapping[str, str], topic: str, name: str
    ) -> None:
        try:
            await handler(payload, params)
        except asyncio.CancelledError:
            raise
        except Exception:
            metrics.HANDLER_ERRORS.labels(self.service, name).inc()
            log.exception("handler_failed", extra={"topic": topic})

    def _check(
        self, sub: _Subscription[Any], payload: Message, params: Mapping[str, str]
    ) -> tuple[str, str] | None:
        """Identity and freshness; None when the message may be acted on."""
        for param, field in sub.spec.identity:
            claimed = getattr(payload, field)
            if claimed != params[param]:
                return "identity", f"{field}={claimed!r} on the topic of {params[param]!r}"
        if sub.spec.stamp is None or sub.observe:
            return None
        s = self.settings
        age_ms = (now_ns() - getattr(payload, sub.spec.stamp)) / 1e6 + s.clock_offset_ms
        if age_ms > s.max_age_ms:
            return "stale", f"{age_ms:.1f} ms old (limit {s.max_age_ms:g} ms)"
        if -age_ms > s.max_future_ms:
            return "from_future", f"stamped {-age_ms:.0f} ms ahead of now"
        self._child(metrics.INPUT_AGE, sub.spec.name).observe(max(0.0, age_ms) / 1e3)
        return None

    def _child(self, metric: Any, topic_name: str) -> Any:
        """`metric.labels(service, topic)`, looked up once (per message it is measurable)."""
        key = (id(metric), topic_name)
        child = self._metric_children.get(key)
        if child is None:
            child = self._metric_children[key] = metric.labels(self.service, topic_name)
        return child

    def _reject(self, spec: TopicSpec[Any], topic: str, reason: str, detail: str) -> None:
        metrics.REJECTED.labels(self.service, spec.name, reason).inc()
        self._sampled(
            logging.WARNING, "message_rejected", spec.name, reason, topic=topic, detail=detail
        )

    def _sampled(self, level: int, name: str, *key: str, **fields: Any) -> None:
        suppressed = self._logs.allow(name, *key)
        if suppressed is None:
            return
        if suppressed:
            fields["suppressed_since_last"] = suppressed
        event(log, level, name, topic_name=key[0] if key else "", **fields)

    def _status(self, state: Literal["online", "offline"]) -> ServiceStatus:
        return ServiceStatus(
            service=self.identity,
            instance=self.instance,
            state=state,
            t_ns=now_ns(),
            version=self._version,
        )

    # -- introspection ------------------------------------------------------------------
    def socket_nodelay(self) -> bool:
        """Whether TCP_NODELAY is set on the live socket (False when not connected)."""
        client = self._client
        sock = client._client.socket() if client is not None else None
        if isinstance(sock, _ReadAhead):
            sock = sock.raw
        if not isinstance(sock, socket.socket):
            return False
        return bool(sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY))


@contextlib.asynccontextmanager
async def _entered(client: aiomqtt.Client) -> AsyncIterator[aiomqtt.Client]:
    """`async with client`, except that a connect that fails or times out also closes its
    socket (aiomqtt leaves it open, with its reader on the loop, when the CONNACK is late)."""
    try:
        await client.__aenter__()
    except BaseException:
        with contextlib.suppress(Exception):
            client._client._sock_close()
        raise
    sock = client._client._sock
    if sock is not None and not isinstance(sock, _ReadAhead):
        # Up to here paho read exactly what it parsed, so nothing is left behind.
        client._client._sock = _ReadAhead(sock)
    try:
        yield client
    except BaseException as exc:
        try:
            await client.__aexit__(type(exc), exc, exc.__traceback__)
        finally:
            _retrieve(client)
        raise
    try:
        await client.__aexit__(None, None, None)
    finally:
        _retrieve(client)


def _retrieve(client: aiomqtt.Client) -> None:
    """aiomqtt leaves the exception of a lost session in a future nobody reads (its message
    iterator raises a new one); asyncio would log it as never retrieved when it is collected,
    at some random later moment."""
    fut = client._disconnected
    if fut.done() and not fut.cancelled():
        fut.exception()


class _ReadAhead:
    """paho reads a packet in three or four `recv`s (the type byte, each length byte, the
    rest) and aiomqtt one packet per event-loop turn: at 10,000 messages a second that is
    40,000 system calls and 10,000 loop turns, the largest cost of receiving. This socket
    reads up to 64 KiB at once and serves paho's small reads from it; `pending()` (which
    aiomqtt asks, as of TLS sockets) makes aiomqtt parse all that was read in one turn.
    One read-ahead per turn: a packet cut at its end is finished with plain reads, so a
    stream that never pauses cannot keep the loop in the reader."""

    __slots__ = ("_buf", "_pos", "_sock", "_turn_done")

    def __init__(self, sock: Any) -> None:
        self._sock = sock
        self._buf = b""
        self._pos = 0
        self._turn_done = True  # the last `pending()` said 0: the next read starts a turn

    def recv(self, n: int) -> bytes:
        if self._pos == len(self._buf):
            if not self._turn_done:
                return bytes(self._sock.recv(n))  # the rest of a packet cut at the end
            self._turn_done = False
            data: bytes = self._sock.recv(max(n, 65536))  # raises as before when none is there
            if len(data) <= n:
                return data  # b"" at the end of the stream
            self._buf, self._pos = data, 0
        out = self._buf[self._pos : self._pos + n]
        self._pos += len(out)
        return out

    def pending(self) -> int:
        inner = int(self._sock.pending()) if hasattr(self._sock, "pending") else 0
        left = len(self._buf) - self._pos + inner
        if not left:
            self._turn_done = True
        return left

    @property
    def raw(self) -> Any:
        return self._sock

    def __getattr__(self, name: str) -> Any:
        return getattr(self._sock, name)


def _raise_if_cancelling() -> None:
    """Re-raise a cancellation that Python 3.11's `asyncio.wait_for` swallowed.

    aiomqtt awaits QoS 1 acknowledgements through `wait_for`; when the PUBACK and a cancel
    arrive in the same loop iteration, 3.11 returns the result and drops the cancel
    (fixed in 3.12), which would leave a cancelled service running forever.
    """
    task = asyncio.current_task()
    if task is not None and task.cancelling():
        raise asyncio.CancelledError


def _check_granted(filters: list[tuple[str, int]], granted: Any) -> None:
    """A refused filter (SUBACK 0x80 or above) fails the session: a broker that could not set
    up a subscription (a cluster node still electing its leaders) would otherwise leave the
    service deaf; reconnecting (to another node) is the cure."""
    codes = [int(getattr(g, "value", g)) for g in (granted or ())]
    refused = [f for (f, _), c in zip(filters, codes, strict=False) if c >= 0x80]
    if refused:
        raise aiomqtt.MqttError(f"subscription refused for {refused}")


@functools.cache
def _props(expiry_s: int | None) -> Properties | None:
    """One Properties per expiry, shared by every publish (paho only reads it), packed once:
    paho packs the properties of every publish again (~25 µs), the same bytes each time."""
    if expiry_s is None:
        return None
    props = Properties(PacketTypes.PUBLISH)  # type: ignore[no-untyped-call]
    props.MessageExpiryInterval = expiry_s
    packed = props.pack()  # type: ignore[no-untyped-call]
    object.__setattr__(props, "pack", lambda: packed)  # its __setattr__ admits properties only
    return props


def _is_json_error(exc: ValidationError) -> bool:
    return any(e["type"] == "json_invalid" for e in exc.errors())


def _first_error(exc: ValidationError) -> str:
    err = exc.errors()[0]
    loc = ".".join(str(p) for p in err["loc"])
    return f"{loc}: {err['msg']}"[:200]


async def hold(bus: Bus) -> None:
    """Keep `bus`'s session until cancelled: for a bus that lives in a task of its own
    (tests, benchmarks); the session is still the one `async with`."""
    async with bus:
        await asyncio.Future()
