"""The serial link to the arm board (pyserial-asyncio): framed, checksummed, acknowledged.

Structural guard: the driver asks `mode()` before every write and refuses while the mode is
Digital2Digital, so no code path can put a hardware frame on the wire in that mode.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable

from services.arm_commander import frames, metrics
from services.arm_commander.drivers import DriverKind
from services.arm_commander.safety import expired
from shared.logs import event
from shared.schemas import ArmCommand, Mode, now_ns

log = logging.getLogger("greentwin.arm.serial")
ACK_TIMEOUT_S = 0.5


class HardwareRefused(RuntimeError):
    """A hardware write was attempted while the mode forbids it."""


class SerialDriver:
    kind: DriverKind = "serial"
    hardware = True

    def __init__(self, arm: str, port: str, baudrate: int, mode: Callable[[], Mode]) -> None:
        self.arm = arm
        self.port = port
        self.baudrate = baudrate
        self._mode = mode
        self._writer: asyncio.StreamWriter | None = None
        self._parser = frames.FrameParser()
        self._pending: dict[int, float] = {}
        self._reported: tuple[float, ...] | None = None
        self.flags = 0
        self.acks = 0
        self.last_ack_s: float | None = None
        self.sent = 0
        self._last_bad_log: dict[str, float] = {}

    @property
    def connected(self) -> bool:
        if self._writer is None:
            return False
        oldest = min(self._pending.values(), default=None)
        return oldest is None or time.monotonic() - oldest < 2 * ACK_TIMEOUT_S

    def reported(self) -> tuple[float, ...] | None:
        return self._reported

    async def send(self, cmd: ArmCommand) -> bool:
        if self._mode() == "Digital2Digital":
            metrics.HARDWARE_REFUSED.labels(self.arm).inc()
            raise HardwareRefused("Digital2Digital: the arm hardware must not move")
        if expired(cmd.expires_ns, now_ns()):
            metrics.DROPPED.labels(self.arm, "expired").inc()
            return False
        writer = self._writer
        if writer is None:
            metrics.DROPPED.labels(self.arm, "disconnected").inc()
            return False
        seq = cmd.seq & 0xFFFF
        writer.write(frames.encode_command(seq, cmd.joints.as_tuple()))
        self._expire_pending()
        self._pending[seq] = time.monotonic()
        self.sent += 1
        return True

    async def stop(self) -> None:
        """Release all outputs (used on shutdown); allowed in every mode: it moves nothing."""
        if self._writer is not None:
            self._writer.write(frames.encode_stop(0))
            with contextlib.suppress(OSError):
                await self._writer.drain()

    def _expire_pending(self) -> None:
        now = time.monotonic()
        for seq, t in list(self._pending.items()):
            if now - t > ACK_TIMEOUT_S:
                del self._pending[seq]
                metrics.ACKS_MISSING.labels(self.arm).inc()

    async def run(self) -> None:
        """Open the port, read acks and states; reopen after errors."""
        import serial_asyncio

        while True:
            try:
                reader, writer = await serial_asyncio.open_serial_connection(
                    url=self.port, baudrate=self.baudrate
                )
            except (OSError, ValueError) as exc:
                event(log, logging.WARNING, "serial_open_failed", port=self.port, error=str(exc))
                await asyncio.sleep(1.0)
                continue
            self._writer = writer
            event(log, logging.INFO, "serial_open", port=self.port, baudrate=self.baudrate)
            try:
                while True:
                    data = await reader.read(256)
                    if not data:
                        raise OSError("serial port closed")
                    self._on_bytes(data)
            except OSError as exc:
                event(log, logging.WARNING, "serial_lost", port=self.port, error=str(exc))
            finally:
                self._writer = None
                writer.close()
            await asyncio.sleep(1.0)

    def _on_bytes(self, data: bytes) -> None:
        before = dict(self._parser.errors)
        for frame in self._parser.feed(data):
            if frame.kind == frames.ACK:
                acked, _result = frame.ack()
                if self._pending.pop(acked, None) is not None:
                    self.acks += 1
                    self.last_ack_s = time.monotonic()
            elif frame.kind == frames.STATE:
                self._reported = frame.joints_deg()
                self.flags = frame.flags()
        for reason, n in self._parser.errors.items():
            if n > before.get(reason, 0):
                metrics.BAD_FRAMES.labels(self.arm, reason).inc(n - before.get(reason, 0))
                now = time.monotonic()
                if now - self._last_bad_log.get(reason, -1e9) >= 1.0:  # a noisy line: 1 log/s
                    self._last_bad_log[reason] = now
                    event(log, logging.WARNING, "bad_frame", port=self.port, reason=reason, total=n)
