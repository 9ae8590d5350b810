"""The arm's geometry for a renderer (the twin's page), read off the compiled MJCF.

Bodies in tree order with their rest pose relative to the parent, their joint and their
geoms in MuJoCo's terms (box: half sizes; capsule and cylinder: radius, half length along
the geom's z). The page builds its three.js arm from this, so it has no copy of the lengths.
"""

from __future__ import annotations

from typing import Literal

import mujoco
from pydantic import BaseModel, ConfigDict

from shared.armmodel.model import HINGES, JAWS, gripper_map, joint_ranges_deg
from shared.armmodel.scene import Scene
from shared.armmodel.world import build_world

Vec = tuple[float, ...]
_GEOM: dict[int, Literal["plane", "sphere", "capsule", "cylinder", "box"]] = {
    int(mujoco.mjtGeom.mjGEOM_PLANE): "plane",
    int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere",
    int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsule",
    int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder",
    int(mujoco.mjtGeom.mjGEOM_BOX): "box",
}


class _Out(BaseModel):
    model_config = ConfigDict(frozen=True)


class Geom(_Out):
    name: str
    type: Literal["plane", "sphere", "capsule", "cylinder", "box"]
    size: Vec
    pos: Vec
    quat: Vec  # w, x, y, z
    rgba: Vec


class Joint(_Out):
    name: str
    type: Literal["hinge", "slide"]
    axis: Vec


class Body(_Out):
    name: str
    parent: str | None  # None: the arm's root, placed at `ArmGeometry.mount_*`
    pos: Vec
    quat: Vec
    joint: Joint | None
    geoms: list[Geom]


class GripperOpen(_Out):
    """Each jaw's slide = offset_m + span_m · clip(deg, 0, full_deg) / full_deg."""

    offset_m: float
    span_m: float
    full_deg: float


class ArmGeometry(_Out):
    source: str  # the file it came from
    mount_pos: Vec
    mount_quat: Vec
    bodies: list[Body]
    servos: dict[str, list[str]]  # servo → the joints it drives
    gripper_open: GripperOpen
    limits_deg: dict[str, tuple[float, float]]


def _r(v: object) -> Vec:
    return tuple(round(float(x), 6) for x in v)  # type: ignore[attr-defined]


def arm_geometry(scene: Scene) -> ArmGeometry:
    m = build_world(scene)
    root = m.body("arm").id
    bodies = []
    for b in range(root, m.nbody):
        jnt = None
        if m.body_jntnum[b]:
            j = m.body_jntadr[b]
            kind = "hinge" if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE else "slide"
            jnt = Joint(name=m.joint(j).name, type=kind, axis=_r(m.jnt_axis[j]))
        geoms = [
            Geom(
                name=m.geom(g).name,
                type=_GEOM[int(m.geom_type[g])],
                size=_r(m.geom_size[g]),
                pos=_r(m.geom_pos[g]),
                quat=_r(m.geom_quat[g]),
                rgba=_r(m.geom_rgba[g]),
            )
            for g in range(m.ngeom)
            if m.geom_bodyid[g] == b
        ]
        parent = int(m.body_parentid[b])
        bodies.append(
            Body(
                name=m.body(b).name,
                parent=None if b == root else m.body(parent).name,
                pos=(0.0, 0.0, 0.0) if b == root else _r(m.body_pos[b]),
                quat=(1.0, 0.0, 0.0, 0.0) if b == root else _r(m.body_quat[b]),
                joint=jnt,
                geoms=geoms,
            )
        )
    g = gripper_map(m)
    return ArmGeometry(
        source="shared/armmodel/arm.xml",
        mount_pos=_r(m.body_pos[root]),
        mount_quat=_r(m.body_quat[root]),
        bodies=bodies,
        servos={**{h: [h] for h in HINGES}, "gripper": list(JAWS)},
        gripper_open=GripperOpen(offset_m=g.offset_m, span_m=g.span_m, full_deg=g.full_deg),
        limits_deg=joint_ranges_deg(m),
    )
