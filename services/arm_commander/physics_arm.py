"""The simulated arm on MuJoCo: the servos of arm.xml, gravity, contacts with the scene.

Pure and clock-free like the kinematic `ServoModel`: `command(t, target)` queues a target
that reaches the servos `latency_s` later; `advance(t)` steps the physics at the model's
fixed timestep (2 ms) up to t and reports the joint angles as the board does. A caller that
falls behind more than `max_catch_up_s` skips ahead instead of bursting thousands of steps.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence

import mujoco

from shared.armmodel.model import QposMap, actuator_order_ok, ctrl_from_deg
from shared.armmodel.scene import Scene
from shared.armmodel.world import build_world

Joints = tuple[float, ...]


class PhysicsArm:
    def __init__(
        self,
        scene: Scene,
        start: Sequence[float],
        *,
        latency_s: float = 0.015,
        max_catch_up_s: float = 0.5,
    ) -> None:
        self.model = build_world(scene)
        if not actuator_order_ok(self.model):
            raise ValueError("arm.xml's actuators must be the six servos in ARM_JOINTS order")
        self.data = mujoco.MjData(self.model)
        self.qmap = QposMap(self.model)
        self.latency_s = latency_s
        self.max_catch_up_s = max_catch_up_s
        self.qmap.write(self.data.qpos, start)
        self.data.ctrl[:] = ctrl_from_deg(self.qmap.gripper, start)
        mujoco.mj_forward(self.model, self.data)
        self.t_s: float | None = None
        self.steps = 0
        self._pending: deque[tuple[float, Joints]] = deque()

    def command(self, t_s: float, target: Sequence[float]) -> None:
        self.advance(t_s)
        self._pending.append((t_s + self.latency_s, tuple(target)))

    def advance(self, t_s: float) -> Joints:
        if self.t_s is None:
            self.t_s = t_s
        dt = float(self.model.opt.timestep)
        self.t_s = max(self.t_s, t_s - self.max_catch_up_s)
        while self.t_s + dt <= t_s + 1e-9:  # float sums of dt fall a hair short
            while self._pending and self._pending[0][0] <= self.t_s:
                target = self._pending.popleft()[1]
                self.data.ctrl[:] = ctrl_from_deg(self.qmap.gripper, target)
            mujoco.mj_step(self.model, self.data)
            self.t_s += dt
            self.steps += 1
        return self.reported()

    def reported(self) -> Joints:
        return self.qmap.read(self.data.qpos)

    def contacts(self) -> list[tuple[str, str]]:
        """(arm geom, scene geom) pairs touching now."""
        m, d = self.model, self.data
        arm = m.body("arm").id
        out = []
        for i in range(d.ncon):
            g1, g2 = int(d.contact[i].geom1), int(d.contact[i].geom2)
            link, other = (g1, g2) if m.geom_bodyid[g1] >= arm else (g2, g1)
            out.append((m.geom(link).name, m.geom(other).name))
        return out
