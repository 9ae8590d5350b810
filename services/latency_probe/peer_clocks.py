"""Clocks: this probe's own (`Clock`) and the other hosts' offsets from it (`ClockSync`,
its pings and echoes on the bus; the estimation itself is `offset_estimator.py`).

`Clock` is the wall clock, or (tests, experiments) one deliberately offset and drifting: a
probe instance started with `GREENTWIN_PROBE_CLOCK_OFFSET_MS` / `..._CLOCK_DRIFT_PPM` stamps
its pings and echoes as a host whose clock is that far off would, so the offset estimator can
be tested end to end over a real broker on one machine.

Each probe instance answers pings addressed to it (`probe/{probe_id}/ping`) with an echo on
`probe/{origin}/echo`, and pings its `peers`; the echoes feed one `OffsetEstimator` per peer.
`clock_of(service)` gives the offset of the host a service runs on (`host_of`), for the stage
arithmetic.
"""

from __future__ import annotations

import asyncio
import time
from collections import OrderedDict
from collections.abc import Callable, Mapping

from services.latency_probe import metrics
from services.latency_probe.offset_estimator import Exchange, OffsetEstimate, OffsetEstimator
from services.latency_probe.recorder import Recorder
from services.latency_probe.settings import ProbeSettings
from shared.mqtt import Bus
from shared.schemas import ProbeEcho, ProbePing
from shared.topics import PROBE_ECHO, PROBE_PING

Reject = Callable[..., None]


class Clock:
    """now_ns() = wall clock + offset + drift · (time since the clock was made)."""

    def __init__(self, offset_ms: float = 0.0, drift_ppm: float = 0.0) -> None:
        self.offset_ns = offset_ms * 1e6
        self.drift = drift_ppm * 1e-6
        self._t0 = time.time_ns()

    def now_ns(self) -> int:
        t = time.time_ns()
        if not self.offset_ns and not self.drift:
            return t
        return int(t + self.offset_ns + self.drift * (t - self._t0))

    def true_offset_ns(self, at_wall_ns: int) -> float:
        """This clock minus the wall clock at a wall-clock moment (for tests)."""
        return self.offset_ns + self.drift * (at_wall_ns - self._t0)


class ClockUnknown(LookupError):
    """A service's host has no offset estimate yet."""


class ClockSync:
    def __init__(
        self, bus: Bus, settings: ProbeSettings, clock: Clock, rec: Recorder, reject: Reject
    ) -> None:
        self.bus = bus
        self.s = settings
        self.clock = clock
        self.rec = rec
        self._reject = reject
        self.estimators = {p: OffsetEstimator(window=settings.window) for p in settings.peers}
        self._pending: OrderedDict[tuple[str, int], int] = OrderedDict()
        self._ping_seq = 0

    def register(self) -> None:
        self.bus.subscribe(PROBE_PING, self.on_ping, peer=self.s.probe_id)
        self.bus.subscribe(PROBE_ECHO, self.on_echo, peer=self.s.probe_id)

    def host_estimate(self, service: str) -> OffsetEstimate | None:
        """The offset estimate of the peer that shares `service`'s clock, now (None: none yet,
        or the service shares the probe's clock)."""
        peer = self.s.host_of.get(service) or self.s.host_of.get(service.split("-")[0])
        if peer is None or peer == self.s.probe_id or peer not in self.estimators:
            return None
        return self.estimators[peer].estimate(self.clock.now_ns())

    def clock_of(self, service: str) -> tuple[float, float]:
        """Offset (peer − probe) and uncertainty in ns of the host a service runs on."""
        name = service.split("-")[0]
        peer = self.s.host_of.get(service) or self.s.host_of.get(name)
        if peer is None or peer == self.s.probe_id:
            return 0.0, 0.0
        est = (
            self.estimators[peer].estimate(self.clock.now_ns()) if peer in self.estimators else None
        )
        if est is None:
            raise ClockUnknown(peer)
        return est.offset_ns, est.uncertainty_ns

    async def on_ping(self, ping: ProbePing, _params: Mapping[str, str]) -> None:
        t2 = self.clock.now_ns()
        echo = ProbeEcho(
            origin=ping.origin,
            peer=self.s.probe_id,
            seq=ping.seq,
            t1_ns=ping.t1_ns,
            t2_ns=t2,
            t3_ns=self.clock.now_ns(),
        )
        await self.bus.publish(PROBE_ECHO, echo, peer=ping.origin)

    async def on_echo(self, echo: ProbeEcho, _params: Mapping[str, str]) -> None:
        t4 = self.clock.now_ns()
        sent = self._pending.pop((echo.peer, echo.seq), None)
        if sent is None or sent != echo.t1_ns or echo.origin != self.s.probe_id:
            self._reject("probe_echo", "unknown_echo", peer=echo.peer, seq=echo.seq)
            return
        est = self.estimators.get(echo.peer)
        if est is None:
            self._reject("probe_echo", "unknown_peer", peer=echo.peer)
            return
        ex = Exchange(echo.t1_ns, echo.t2_ns, echo.t3_ns, t4)
        problem = est.add(ex)
        if problem is not None:
            self._reject("probe_echo", problem, peer=echo.peer, seq=echo.seq)
            return
        metrics.PING_RTT.labels(echo.peer).observe(ex.delay_ns / 1e9)
        now = est.estimate(t4)
        if now is not None:
            metrics.CLOCK_OFFSET.labels(echo.peer).set(now.offset_ns / 1e9)
            metrics.CLOCK_UNCERTAINTY.labels(echo.peer).set(now.uncertainty_ns / 1e9)
            metrics.CLOCK_DRIFT.labels(echo.peer).set(now.drift_ppm)
            self.rec.row(
                "clock",
                t4,
                echo.peer,
                now.offset_ns / 1e6,
                now.uncertainty_ns / 1e6,
                now.drift_ppm,
                now.drift_uncertainty_ppm,
                ex.delay_ns / 1e6,
                now.n,
            )

    async def ping_loop(self) -> None:
        while True:
            if self.bus.connected.is_set():
                for peer in self.s.peers:
                    self._ping_seq += 1
                    t1 = self.clock.now_ns()
                    self._pending[(peer, self._ping_seq)] = t1
                    while len(self._pending) > 1024:
                        self._pending.popitem(last=False)
                    ping = ProbePing(origin=self.s.probe_id, seq=self._ping_seq, t1_ns=t1)
                    await self.bus.publish(PROBE_PING, ping, peer=peer)
            await asyncio.sleep(self.s.ping_interval_s)
