"""The arm commander's body: bus handlers, the control tick and the state publisher.

Inputs set goals and trigger a command at once (so a glove sample's frame leaves without
waiting for a tick); a tick at the control period sends the watchdog's holds, the slow move
to the safe pose and the twin targets' remaining steps.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Coroutine, Mapping
from typing import Any

from services.arm_commander import metrics
from services.arm_commander.commander import Commander
from services.arm_commander.config import ArmConfig
from services.arm_commander.drivers import ArmDriver, ServoModelDriver
from services.arm_commander.guarding import load_guard
from services.arm_commander.serial_link import HardwareRefused, SerialDriver
from services.arm_commander.settings import ArmSettings
from shared.logs import event
from shared.mqtt import Bus
from shared.runner import Body
from shared.schemas import ArmCommand, ArmTarget, EStop, GloveSample, TwinMode, now_ns
from shared.schemas.arm import ArmStatus
from shared.topics import (
    ARM_COMMAND,
    ARM_ESTOP,
    ARM_REPLY,
    ARM_STATE,
    GLOVE_SAMPLE,
    TWIN_ARM_TARGET,
    TWIN_MODE,
)

log = logging.getLogger("greentwin.arm")


class ArmService:
    def __init__(self, bus: Bus, settings: ArmSettings, driver: ArmDriver | None = None) -> None:
        self.bus = bus
        self.settings = settings
        self.config = ArmConfig.load(settings.config_file)
        guard = load_guard(settings.scene_file)
        self.serial: SerialDriver | None = None
        if driver is None:
            if settings.driver == "serial" and settings.port:
                self.serial = SerialDriver(
                    settings.arm, settings.port, settings.baudrate, mode=lambda: self.c.mode
                )
                driver = self.serial
            else:
                driver = ServoModelDriver(self.config, scene=guard.scene)
        self.c = Commander(
            settings.arm,
            self.config,
            driver,
            default_mode=settings.default_mode,
            glove=settings.glove,
            guard=guard,
        )
        self._lock = asyncio.Lock()
        self._last_status: ArmStatus | None = None
        self.commands_published = 0

    def register(self) -> None:
        self.bus.subscribe(
            GLOVE_SAMPLE,
            self.on_sample,
            **({"glove": self.settings.glove} if self.settings.glove else {}),
        )
        self.bus.subscribe(TWIN_ARM_TARGET, self.on_target)
        self.bus.subscribe(TWIN_MODE, self.on_mode)
        self.bus.subscribe(ARM_ESTOP, self.on_estop, arm=self.settings.arm)

    # -- handlers -----------------------------------------------------------------------
    async def on_sample(self, s: GloveSample, _params: Mapping[str, str]) -> None:
        if self.c.on_sample(s, now_ns()):
            await self.step()

    async def on_target(self, t: ArmTarget, _params: Mapping[str, str]) -> None:
        reply = self.c.on_target(t, now_ns())
        if reply is None:
            return
        await self.bus.publish(ARM_REPLY, reply, arm=self.settings.arm)
        if reply.outcome != "rejected":
            await self.step()
        else:
            event(log, logging.INFO, "target_rejected", id=t.correlation_id, reason=reply.reason)

    async def on_mode(self, m: TwinMode, _params: Mapping[str, str]) -> None:
        if self.c.on_mode(m.mode):
            await self.publish_state_if_changed(force=True)

    async def on_estop(self, e: EStop, _params: Mapping[str, str]) -> None:
        if self.c.on_estop(e):
            await self.step()
            await self.publish_state_if_changed(force=True)

    # -- output -------------------------------------------------------------------------
    async def step(self) -> None:
        async with self._lock:
            cmd = self.c.next_command()
            if cmd is None:
                return
            driver = self.c.driver
            try:
                sent = await driver.send(cmd)
            except HardwareRefused as exc:
                self.c.undo_last_command()
                event(log, logging.ERROR, "hardware_refused", arm=self.c.arm, error=str(exc))
                return
            if not sent:
                self.c.undo_last_command()  # desired stays what the arm really got
            else:
                metrics.COMMANDS.labels(self.c.arm, driver.kind, cmd.source).inc()
                if cmd.hops:
                    dt = (now_ns() - cmd.hops[-1].rx_ns) / 1e9
                    metrics.LATENCY.labels(self.c.arm, driver.kind).observe(dt)
                # Only what goes to an arm is an arm command; Digital2Digital publishes none.
                if self.c.mode != "Digital2Digital":
                    await self._publish_command(cmd)
        await self.publish_state_if_changed()

    async def _publish_command(self, cmd: ArmCommand) -> None:
        if await self.bus.publish(ARM_COMMAND, cmd, arm=self.c.arm):
            self.commands_published += 1

    async def publish_state_if_changed(self, *, force: bool = False) -> None:
        status, _ = self.c.status()
        if force or status != self._last_status:
            await self.publish_state()

    async def publish_state(self) -> None:
        state = self.c.state()
        for s in ("ok", "halted", "safe_pose", "estop", "simulated", "disconnected"):
            metrics.STATUS.labels(self.c.arm, s).set(1 if s == state.status else 0)
        if state.status != self._last_status:
            event(
                log,
                logging.INFO,
                "arm_status",
                arm=self.c.arm,
                status=state.status,
                detail=state.detail,
            )
        self._last_status = state.status
        await self.bus.publish(ARM_STATE, state, arm=self.c.arm)

    # -- loops --------------------------------------------------------------------------
    async def tick_loop(self) -> None:
        period = self.config.period_s
        loop = asyncio.get_running_loop()
        t_next = loop.time()
        while True:
            t_next += period
            await asyncio.sleep(max(0.0, t_next - loop.time()))
            if loop.time() - t_next > 5 * period:
                t_next = loop.time()  # fell far behind (a loaded machine): do not burst
            last = self.c.last_step_s
            if last is None or self.c.clock() - last >= 0.75 * period:
                await self.step()
            await self.publish_state_if_changed()

    async def state_loop(self) -> None:
        while True:
            await asyncio.sleep(1.0 / self.settings.state_rate_hz)
            await self.publish_state()

    async def run(self) -> None:
        # No wait for the broker: the watchdog and the board link run without it.
        async with asyncio.TaskGroup() as tg:
            tasks: dict[str, Coroutine[Any, Any, None]] = {
                "tick": self.tick_loop(),
                "state": self.state_loop(),
            }
            if self.serial is not None:
                tasks["serial"] = self.serial.run()
            for name, coro in tasks.items():
                tg.create_task(coro, name=f"arm_commander.{name}")


async def run(bus: Bus, settings: ArmSettings, driver: ArmDriver | None = None) -> None:
    service = ArmService(bus, settings, driver)
    service.register()
    event(
        log,
        logging.INFO,
        "arm_commander_starting",
        arm=settings.arm,
        driver=settings.driver,
        mode=service.c.mode,
    )
    await service.run()


def body_for(settings: ArmSettings) -> Body:
    async def body(bus: Bus) -> None:
        await run(bus, settings)

    return body
