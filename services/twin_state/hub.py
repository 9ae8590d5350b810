"""Pushes states to WebSocket clients: one slot per client (the newest state wins), a sender
task per client, and a send timeout that drops a client that stops reading.

Memory per client is bounded by one pending state plus the transport's write buffer, however
slow the client is; what a slow client misses is counted (`greentwin_twin_ws_coalesced`).
"""

from __future__ import annotations

import asyncio
import itertools
import logging
import time
from collections import deque
from collections.abc import Awaitable, Callable

from services.twin_state import metrics
from shared.logs import event

log = logging.getLogger("greentwin.twin.hub")
Send = Callable[[str], Awaitable[None]]


class RateLimit:
    """A token bucket: on average at most `rate_hz` events a second, with a burst of `burst`.

    A plain "wait 1/rate after each send" limiter fed by a stream of the same rate is a queue
    at 100 % load: every late input delays all later ones, and the lag random-walks up to a
    whole period (we measured +10 ms at 50 Hz). A burst of two lets a late state catch up.
    """

    def __init__(self, rate_hz: float, burst: float = 2.0) -> None:
        self.rate = rate_hz
        self.burst = burst
        self._tokens = burst
        self._t: float | None = None

    def _refill(self, now: float) -> None:
        if self._t is not None:
            self._tokens = min(self.burst, self._tokens + (now - self._t) * self.rate)
        self._t = now

    async def acquire(self, clock: Callable[[], float] = time.monotonic) -> float:
        """Wait until the next event may go, take a token; returns the seconds waited."""
        self._refill(clock())
        waited = 0.0
        if self._tokens < 1.0:
            waited = (1.0 - self._tokens) / self.rate
            await asyncio.sleep(waited)
            self._refill(clock())
        self._tokens -= 1.0
        return waited


class SlowClient(Exception):
    """The client did not accept one message within the send timeout."""


class HubClient:
    """One connected client: the newest state not yet sent, and its own sender loop."""

    def __init__(self, cid: int, send: Send, send_timeout_s: float, rate_hz: float) -> None:
        self.cid = cid
        self._send = send
        self._timeout = send_timeout_s
        self._limit = RateLimit(rate_hz)
        self._pending: tuple[int, str] | None = None
        # answers to the client's own requests; a callable is rendered as it is sent (a clock
        # echo stamps its send time there)
        self._control: deque[str | Callable[[], str]] = deque(maxlen=16)
        self._ready = asyncio.Event()
        self.sent = 0
        self.coalesced = 0
        self.last_version = -1

    @property
    def pending(self) -> int:
        return 0 if self._pending is None else 1

    def offer_control(self, data: str | Callable[[], str]) -> None:
        """An answer meant for this client only; sent before any state, not rate-limited."""
        self._control.append(data)
        self._ready.set()

    def offer(self, version: int, data: str) -> None:
        if self._pending is not None:
            self.coalesced += 1
            metrics.WS_COALESCED.inc()
        self._pending = (version, data)
        self._ready.set()

    async def run(self) -> None:
        """Send until cancelled; raises SlowClient when one send takes too long."""
        while True:
            await self._ready.wait()
            if self._control:
                answer = self._control.popleft()
                await self._send_one(answer() if callable(answer) else answer)
                if not self._control and self._pending is None:
                    self._ready.clear()
                continue
            await self._limit.acquire()  # never faster than the display rate
            self._ready.clear()
            item, self._pending = self._pending, None
            if self._control:
                self._ready.set()
            if item is None:
                continue
            version, data = item
            await self._send_one(data)
            self.sent += 1
            self.last_version = version

    async def _send_one(self, data: str) -> None:
        try:
            async with asyncio.timeout(self._timeout):
                await self._send(data)
        except TimeoutError as exc:
            raise SlowClient(f"client {self.cid} took > {self._timeout} s") from exc


class Hub:
    """The set of clients; `broadcast` never blocks."""

    def __init__(self, send_timeout_s: float, rate_hz: float) -> None:
        self._timeout = send_timeout_s
        self._rate = rate_hz
        self._ids = itertools.count(1)
        self.clients: dict[int, HubClient] = {}
        self.latest: tuple[int, str] | None = None

    def add(self, send: Send) -> HubClient:
        client = HubClient(next(self._ids), send, self._timeout, self._rate)
        self.clients[client.cid] = client
        metrics.WS_CLIENTS.set(len(self.clients))
        if self.latest is not None:
            client.offer(*self.latest)  # a new client starts from the current state
        return client

    def remove(self, client: HubClient, reason: str) -> None:
        if self.clients.pop(client.cid, None) is not None:
            metrics.WS_CLIENTS.set(len(self.clients))
            if reason == "slow":
                metrics.WS_DROPPED_CLIENTS.inc()
            event(
                log,
                logging.INFO,
                "ws_client_left",
                client=client.cid,
                reason=reason,
                sent=client.sent,
                coalesced=client.coalesced,
            )

    def broadcast(self, version: int, data: str) -> None:
        self.latest = (version, data)
        for client in list(self.clients.values()):
            client.offer(version, data)
