"""The collision guard: is a pose, or the straight joint-space path to it, clear of the scene?

Kinematics and collision detection only (`mj_kinematics` + `mj_collision`, no dynamics): the
scene's geoms carry the clearance as their contact margin, so any contact MuJoCo reports is
an arm link closer than the clearance to an obstacle. A path is sampled at most
`max_gap_deg` apart on every joint (a 2° step moves the gripper ~1 cm at full reach, the
default clearance). A pose that starts inside the clearance may still move if it does not
get closer (so an arm left there can be driven out).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from shared.armmodel.model import QposMap
from shared.armmodel.scene import Scene
from shared.armmodel.world import build_world

Pose = tuple[float, ...]


@dataclass(frozen=True)
class Collision:
    link: str  # the arm's geom
    obstacle: str  # the scene object ("floor" for the floor plane)
    distance_m: float  # negative: inside the obstacle
    pose: Pose  # the six servo angles where it happens
    clearance_m: float

    @property
    def reason(self) -> str:
        pose = " ".join(f"{a:.0f}" for a in self.pose)
        mm, clear = self.distance_m * 1000, self.clearance_m * 1000
        gap = f"{-mm:.0f} mm inside it" if mm < 0 else f"{mm:.0f} mm off, clearance {clear:.0f} mm"
        return f"collision: {self.link} would hit {self.obstacle} ({gap}) at [{pose}]"


class CollisionGuard:
    def __init__(self, scene: Scene, *, max_gap_deg: float = 2.0) -> None:
        self.scene = scene
        self.max_gap_deg = max_gap_deg
        self.model = build_world(scene, margin_m=scene.clearance_m)
        self.data = mujoco.MjData(self.model)
        self.qmap = QposMap(self.model)
        self._arm = self.model.body("arm").id
        self._last: tuple[Pose, Collision | None] | None = None
        self.checks = 0  # poses evaluated, for the benchmark

    def pose(self, deg: Sequence[float]) -> Collision | None:
        """The closest arm–scene contact at this pose, or None when it is clear."""
        key = tuple(deg)
        if self._last is not None and self._last[0] == key:
            return self._last[1]
        m, d = self.model, self.data
        self.qmap.write(d.qpos, key)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        self.checks += 1
        worst: Collision | None = None
        if d.ncon:
            k = int(np.argmin(d.contact.dist[: d.ncon]))
            g1, g2 = (int(g) for g in d.contact.geom[k])
            link, obstacle = (g1, g2) if m.geom_bodyid[g1] >= self._arm else (g2, g1)
            worst = Collision(
                link=m.geom(link).name,
                obstacle=m.geom(obstacle).name,
                distance_m=float(d.contact.dist[k]),
                pose=key,
                clearance_m=self.scene.clearance_m,
            )
        self._last = (key, worst)
        return worst

    def path(self, start: Sequence[float], end: Sequence[float]) -> Collision | None:
        """The first pose on the way from `start` to `end` (inclusive) that would collide."""
        a, b = np.asarray(start, dtype=np.float64), np.asarray(end, dtype=np.float64)
        n = max(1, math.ceil(float(np.max(np.abs(b - a))) / self.max_gap_deg))
        before = self.pose(tuple(a.tolist()))
        floor = before.distance_m - 1e-4 if before is not None else math.inf
        for k in range(1, n + 1):
            hit = self.pose(tuple((a + (b - a) * (k / n)).tolist()))
            if hit is not None and hit.distance_m < floor:
                return hit
        return None
