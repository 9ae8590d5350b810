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
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import random
import secrets
import socket
from collections.abc import Awaitable, Callable, Mapping
from dataclasses import dataclass
from types import TracebackType
from typing import Any, Generic, Literal, Self, TypeVar, cast

import aiomqtt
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
_NODELAY = (socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
# Where a topic matches several subscriptions, the most urgent lane takes it.
_LANE_ORDER: dict[Lane, int] = {"safety": 0, "control": 1, "stream": 2, "data": 3}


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


class Bus:
    """Typed publish and subscribe over one reconnecting MQTT 5 session.

    The status topic is `status/{identity}/{instance}`: `identity` is the broker user name
    (else the service name), which the ACL ties to the credential; `instance` tells processes
    of one service apart (shards). `client_id` is random per process and published nowhere, so
    no client can take over another's session by reusing its id.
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
        self.client_id = client_id or unique_client_id(service)
        self._username = username
        self._password = password
        self._version = version
        self._subs: list[_Subscription[Any]] = []
        # topic → (lane, catalogue name): the inbox asks for every message it receives (and
        # for every one a flood supersedes), so the filters are matched once per topic.
        self._routes: dict[str, tuple[Lane | None, str]] = {}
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

    @property
    def broker(self) -> tuple[str, int]:
        """The broker this bus is (or will next be) connected to."""
        return self._addresses[self._at]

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
        client = self._client
        if client is not None and self.connected.is_set():
            # Registered while connected: subscribe now (registrations made before the
            # session starts go out together in its one SUBSCRIBE).
            self._spawn(self._subscribe_late(client, topic_filter, spec.qos))
        return topic_filter

    def unsubscribe(self, topic_filter: str) -> None:
        """Stop handling (and receiving) a filter registered with `subscribe`."""
        self._subs = [x for x in self._subs if x.filter != topic_filter]
        self._routes.clear()
        client = self._client
        if client is not None and self.connected.is_set():
            self._spawn(self._unsubscribe_late(client, topic_filter))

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
        topic = spec.topic(self.site, **params)
        client = self._client
        if client is None or not self.connected.is_set():
            metrics.DROPPED.labels(self.service, spec.name, "disconnected").inc()
            return False
        props = _props(spec.expiry_s) if self.settings.protocol == "5" else None
        try:
            await client.publish(topic, data, qos=spec.qos, retain=spec.retain, properties=props)
        except aiomqtt.MqttError as exc:
            metrics.DROPPED.labels(self.service, spec.name, "publish_failed").inc()
            self._sampled(logging.WARNING, "publish_failed", spec.name, topic=topic, error=str(exc))
            return False
        finally:
            _raise_if_cancelling()
        metrics.PUBLISHED.labels(self.service, spec.name).inc()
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
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        task = self._task
        assert task is not None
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
            try:
                await self._session()
            except aiomqtt.MqttCodeError as exc:
                self._check_refused(exc)
                event(log, logging.WARNING, "mqtt_session_lost", error=str(exc))
            except aiomqtt.MqttError as exc:
                event(log, logging.WARNING, "mqtt_session_lost", error=str(exc))
            finally:
                self._client = None
                self.connected.clear()
                metrics.CONNECTED.labels(self.service).set(0)
            if self.sessions > sessions_before:
                attempt = 0  # the link was up: start the backoff over
            # Fail over: the next broker of the cluster at once; back off only once every
            # broker has been tried.
            self._at = (self._at + 1) % len(self._addresses)
            if len(self._addresses) > 1 and (self._at != 0 or attempt == 0):
                delay = random.uniform(0, self.settings.backoff_base_s / 5)
            else:
                delay = random.uniform(
                    0,
                    min(self.settings.backoff_cap_s, self.settings.backoff_base_s * 1.5**attempt),
                )
                attempt += 1
            event(log, logging.INFO, "mqtt_reconnect_in", delay_s=round(delay, 3))
            _raise_if_cancelling()
            await asyncio.sleep(delay)

    def _new_inbox(self) -> Inbox:
        s = self.settings
        return Inbox(
            self._route,
            control_max=s.inbox_control_max,
            data_topics_max=s.inbox_data_topics_max,
            stream_max=s.inbox_stream_max,
            on_drop=self._dropped_on_receipt,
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
        metrics.DROPPED.labels(self.service, name, reason).inc()
        if reason != "superseded":  # latest-wins is the design, not an event
            self._sampled(logging.WARNING, "message_dropped", name, reason, topic=topic)

    async def _session(self) -> None:
        s = self.settings
        host, port = self.broker
        inbox = self._new_inbox()
        client = aiomqtt.Client(
            host,
            port,
            username=self._username,
            password=self._password,
            identifier=self.client_id,
            protocol=aiomqtt.ProtocolVersion.V5
            if s.protocol == "5"
            else aiomqtt.ProtocolVersion.V311,
            will=aiomqtt.Will(
                STATUS.topic(self.site, service=self.identity, instance=self.instance),
                self._status("offline").to_json(),
                qos=STATUS.qos,
                retain=True,
            ),
            keepalive=s.keepalive_s,
            timeout=s.timeout_s,
            socket_options=[_NODELAY],
            tls_params=aiomqtt.TLSParameters(ca_certs=str(s.ca_file) if s.ca_file else None)
            if s.tls
            else None,
            # aiomqtt builds its queue with this; ours is bounded and prioritized.
            queue_type=cast("type[asyncio.Queue[aiomqtt.Message]]", lambda maxsize=0: inbox),
            max_queued_outgoing_messages=s.publish_inflight_max * 4,
        )
        async with client:
            self._client = client
            self.inbox = inbox
            if self.sessions:
                metrics.RECONNECTS.labels(self.service).inc()
            self.sessions += 1
            filters = list(dict.fromkeys((x.filter, x.spec.qos) for x in self._subs))
            if filters:
                _check_granted(filters, await client.subscribe(filters))
            self.connected.set()
            metrics.CONNECTED.labels(self.service).set(1)
            await self.publish(
                STATUS, self._status("online"), service=self.identity, instance=self.instance
            )
            event(
                log,
                logging.INFO,
                "mqtt_connected",
                host=host,
                port=port,
                client_id=self.client_id,
                instance=self.instance,
                subscriptions=[f for f, _ in filters],
            )
            for hook in self._hooks:
                self._spawn(hook())
            try:
                async with asyncio.TaskGroup() as tg:
                    tg.create_task(self._drain_data(inbox), name=f"{self.service}.data")
                    _raise_if_cancelling()
                    # aiomqtt's iterator serves the inbox's safety and control lanes and
                    # raises when the session drops, which ends the data task too.
                    async for message in client.messages:
                        await self._dispatch(str(message.topic), message)
                        _raise_if_cancelling()
            except* aiomqtt.MqttError as group:
                raise group.exceptions[0] from None
            except* asyncio.CancelledError:
                # Graceful stop: say offline ourselves (the will fires only on a lost link).
                await asyncio.shield(self._say_offline(client))
                raise asyncio.CancelledError from None

    async def _drain_data(self, inbox: Inbox) -> None:
        while True:
            message = await inbox.get_data()
            await self._dispatch(str(message.topic), message)
            _raise_if_cancelling()

    async def _subscribe_late(self, client: aiomqtt.Client, topic_filter: str, qos: int) -> None:
        with contextlib.suppress(aiomqtt.MqttError):
            await client.subscribe(topic_filter, qos=qos)

    async def _unsubscribe_late(self, client: aiomqtt.Client, topic_filter: str) -> None:
        with contextlib.suppress(aiomqtt.MqttError):
            await client.unsubscribe(topic_filter)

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
        rc = exc.rc
        code = rc if isinstance(rc, int) else getattr(rc, "value", None)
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

    async def _dispatch(self, topic: str, message: aiomqtt.Message) -> None:
        raw = message.payload
        data = raw if isinstance(raw, bytes | bytearray) else str(raw).encode()
        for sub in self._subs:
            if not message.topic.matches(sub.filter):
                continue
            params = sub.spec.parse(topic)
            if params is None:
                self._reject(sub.spec, topic, "bad_topic", "topic levels not valid")
                continue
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
            metrics.RECEIVED.labels(self.service, sub.spec.name).inc()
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
        metrics.INPUT_AGE.labels(self.service, sub.spec.name).observe(max(0.0, age_ms) / 1e3)
        return None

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
        if not isinstance(sock, socket.socket):
            return False
        return bool(sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY))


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


def _props(expiry_s: int | None) -> Properties | None:
    if expiry_s is None:
        return None
    props = Properties(PacketTypes.PUBLISH)  # type: ignore[no-untyped-call]
    props.MessageExpiryInterval = expiry_s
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
