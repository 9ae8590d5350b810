"""The one interface every arm driver has, and the servo-model driver.

`ArmDriver.send` takes exactly the `ArmCommand` that is also published on `arm/{arm}/command`;
`reported()` is what the arm says it did (kept apart from what was commanded).
The simulated arm is MuJoCo stepping arm.xml's servos in the scene (`PhysicsArm`).
"""

from __future__ import annotations

import time
from typing import Literal, Protocol

from services.arm_commander.config import ArmConfig
from services.arm_commander.physics_arm import PhysicsArm
from shared.armmodel.scene import Scene, default_scene
from shared.schemas import ARM_JOINTS, ArmCommand

DriverKind = Literal["serial", "servo_model"]


class ArmDriver(Protocol):
    kind: DriverKind
    hardware: bool  # True: frames leave this process for a physical arm

    @property
    def connected(self) -> bool: ...

    async def send(self, cmd: ArmCommand) -> bool:
        """Execute one command; False when refused, expired or not delivered."""
        ...

    def reported(self) -> tuple[float, ...] | None: ...


class ServoModelDriver:
    """Drives the physics arm on the monotonic clock in `scene` (default: the repo's
    greenhouse); never touches hardware."""

    kind: DriverKind = "servo_model"
    hardware = False

    def __init__(
        self,
        config: ArmConfig,
        start: tuple[float, ...] | None = None,
        scene: Scene | None = None,
    ) -> None:
        latency = max(config.servo(j).latency_s for j in ARM_JOINTS)
        self.model = PhysicsArm(
            scene or default_scene(), start or config.safe_pose(), latency_s=latency
        )
        self.sent = 0

    @property
    def connected(self) -> bool:
        return True

    async def send(self, cmd: ArmCommand) -> bool:
        self.model.command(time.monotonic(), cmd.joints.as_tuple())
        self.sent += 1
        return True

    def reported(self) -> tuple[float, ...]:
        return self.model.advance(time.monotonic())
