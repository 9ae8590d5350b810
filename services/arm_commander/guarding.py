"""The collision guard in the commander's path: a step that would collide is not sent.

The guard itself (`shared.armmodel.guard`) is shared with the twin, which refuses an
operator's colliding target before it is published; here it checks each limited step (the
commanded pose and the joint path to it) right before the command goes to a driver.
"""

from __future__ import annotations

import logging
from functools import cache
from pathlib import Path

from services.arm_commander import metrics
from services.arm_commander.safety import Motion
from shared.armmodel.guard import Collision, CollisionGuard
from shared.armmodel.scene import load_scene
from shared.logs import event
from shared.schemas import ARM_JOINTS, ArmCollision, ArmJoints

log = logging.getLogger("greentwin.arm")


@cache
def load_guard(scene_file: Path | None = None) -> CollisionGuard:
    """The guard for a layout file (None: the repo's default scene); one per file."""
    return CollisionGuard(load_scene(scene_file))


def guarded_step(
    guard: CollisionGuard, arm: str, before: Motion, after: Motion, last: Collision | None
) -> tuple[Motion, Collision | None]:
    """`after` when its path from `before` is clear; else a hold at `before` and the hit.

    A hold (no motion) keeps the last refusal: the arm is still held back by it.
    """
    if after.pos == before.pos:
        return after, last
    hit = guard.path(before.pos, after.pos)
    if hit is None:
        return after, None
    metrics.COLLISIONS_REFUSED.labels(arm, hit.link, hit.obstacle).inc()
    if last is None or (last.link, last.obstacle) != (hit.link, hit.obstacle):
        event(log, logging.WARNING, "collision_refused", arm=arm, reason=hit.reason)
    return Motion(before.pos), hit


def as_message(c: Collision, t_ns: int) -> ArmCollision:
    pose = ArmJoints(**{j: round(float(v), 3) for j, v in zip(ARM_JOINTS, c.pose, strict=True)})
    return ArmCollision(
        link=c.link,
        obstacle=c.obstacle,
        distance_mm=round(max(-1000.0, min(1000.0, c.distance_m * 1000)), 2),
        pose=pose,
        t_ns=t_ns,
    )
