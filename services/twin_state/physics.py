"""The twin's view of the physics twin: the arm's geometry and the scene for the page, and
the collision guard that refuses an operator's target before it is published (409)."""

from __future__ import annotations

from pathlib import Path

from shared.armmodel.geometry import ArmGeometry, arm_geometry
from shared.armmodel.guard import CollisionGuard
from shared.armmodel.model import joint_ranges_deg
from shared.armmodel.scene import Scene, load_scene
from shared.schemas import ARM_JOINTS, ArmJoints


class Physics:
    def __init__(self, scene_file: Path | None) -> None:
        self.scene: Scene = load_scene(scene_file)
        self.guard = CollisionGuard(self.scene)
        self.geometry: ArmGeometry = arm_geometry(self.scene)
        self._ranges = joint_ranges_deg()

    def refusal(self, target: ArmJoints, current: ArmJoints | None) -> str | None:
        """Why the target would collide (at the goal, or on the straight way there from where
        the arm last reported), or None. The commander checks its own path again."""
        goal = tuple(
            min(max(v, self._ranges[j][0]), self._ranges[j][1])
            for j, v in zip(ARM_JOINTS, target.as_tuple(), strict=True)
        )
        hit = (
            self.guard.path(current.as_tuple(), goal)
            if current is not None
            else self.guard.pose(goal)
        )
        return hit.reason if hit else None
