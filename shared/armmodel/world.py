"""The arm and a scene compiled into one MuJoCo model (MjSpec), for the guard and the sim."""

from __future__ import annotations

import math

import mujoco

from shared.armmodel.model import ARM_XML, arm_model
from shared.armmodel.scene import Obstacle, Scene, SceneError

# The arm's geoms are contype 1 / conaffinity 2 (arm.xml); the scene's are the mirror image,
# so contacts are only ever arm–scene.
SCENE_CONTYPE, SCENE_CONAFFINITY = 2, 1
_COLOURS = {
    "shelf": (0.55, 0.42, 0.3, 1.0),
    "tray": (0.2, 0.55, 0.35, 1.0),
    "mount": (0.35, 0.37, 0.4, 1.0),
    "wall": (0.5, 0.5, 0.55, 0.4),
    "other": (0.6, 0.6, 0.3, 1.0),
}


def yaw_quat(deg: float) -> list[float]:
    h = math.radians(deg) / 2
    return [math.cos(h), 0.0, 0.0, math.sin(h)]


def colour(o: Obstacle) -> tuple[float, float, float, float]:
    return o.rgba if o.rgba is not None else _COLOURS[o.kind]


def build_world(scene: Scene, *, margin_m: float = 0.0) -> mujoco.MjModel:
    """Compile arm + scene; `margin_m` on the scene's geoms makes contacts appear that far off
    (the guard's clearance), 0 for the simulation."""
    taken = {arm_model().geom(i).name for i in range(arm_model().ngeom)}
    clash = sorted(taken & {o.name for o in scene.objects})
    if clash:
        raise SceneError(scene.name, [f"object names {clash} are the arm's own geoms"])
    spec = mujoco.MjSpec.from_file(str(ARM_XML))
    arm = spec.body("arm")
    arm.pos = list(scene.arm.pos)
    arm.quat = yaw_quat(scene.arm.yaw_deg)
    common = {"contype": SCENE_CONTYPE, "conaffinity": SCENE_CONAFFINITY, "margin": margin_m}
    spec.worldbody.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[0.0, 0.0, 0.05],
        pos=[0.0, 0.0, scene.floor_z],
        rgba=[0.25, 0.22, 0.2, 1.0],
        **common,
    )
    for o in scene.objects:
        box = o.shape == "box"
        spec.worldbody.add_geom(
            name=o.name,
            type=mujoco.mjtGeom.mjGEOM_BOX if box else mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[s / 2 for s in o.size] if box else [o.size[0], o.size[2] / 2, 0.0],
            pos=list(o.pos),
            quat=yaw_quat(o.yaw_deg),
            rgba=list(colour(o)),
            **common,
        )
    return spec.compile()
