"""The arm's MJCF (`arm.xml`) loaded once, and the six servo angles ↔ MuJoCo's qpos.

The only module besides `world.py` that knows the file's names: the five hinge joints carry
the servo names of `ARM_JOINTS`; the gripper servo opens two slide jaws (`jaw_left`,
`jaw_right`) by the file's `gripper_open` numbers.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import mujoco
import numpy as np
import numpy.typing as npt

from shared.schemas.arm import ARM_JOINTS

ARM_XML = Path(__file__).with_name("arm.xml")
HINGES: tuple[str, ...] = ARM_JOINTS[:5]
JAWS: tuple[str, str] = ("jaw_left", "jaw_right")


@dataclass(frozen=True)
class GripperMap:
    """open_m = offset_m + span_m · clip(deg, 0, full_deg) / full_deg (each jaw)."""

    offset_m: float
    span_m: float
    full_deg: float

    def open_m(self, deg: float) -> float:
        return self.offset_m + self.span_m * min(max(deg, 0.0), self.full_deg) / self.full_deg

    def deg(self, open_m: float) -> float:
        return (open_m - self.offset_m) / self.span_m * self.full_deg


def gripper_map(model: mujoco.MjModel) -> GripperMap:
    a, b, c = (float(x) for x in model.numeric("gripper_open").data)
    return GripperMap(a, b, c)


@cache
def arm_model() -> mujoco.MjModel:
    """The arm alone, compiled (cached: it never changes while a process runs)."""
    return mujoco.MjModel.from_xml_path(str(ARM_XML))


def joint_ranges_deg(model: mujoco.MjModel | None = None) -> dict[str, tuple[float, float]]:
    """Each servo's range in degrees, read from the model's joint ranges."""
    m = model if model is not None else arm_model()
    out: dict[str, tuple[float, float]] = {}
    for name in HINGES:
        lo, hi = m.joint(name).range
        out[name] = (round(math.degrees(lo), 3), round(math.degrees(hi), 3))
    g = gripper_map(m)
    lo, hi = m.joint(JAWS[0]).range
    out["gripper"] = (round(g.deg(lo), 3), round(g.deg(hi), 3))
    return out


class QposMap:
    """Writes six servo angles (degrees) into a qpos vector of any model holding the arm."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self.hinges = np.array([model.joint(n).qposadr[0] for n in HINGES], dtype=np.intp)
        self.jaws = np.array([model.joint(n).qposadr[0] for n in JAWS], dtype=np.intp)
        self.gripper = gripper_map(model)

    def write(self, qpos: npt.NDArray[np.float64], deg: Sequence[float]) -> None:
        qpos[self.hinges] = np.radians(deg[:5])
        qpos[self.jaws] = self.gripper.open_m(deg[5])

    def read(self, qpos: npt.NDArray[np.float64]) -> tuple[float, ...]:
        hinges = np.degrees(qpos[self.hinges])
        return (*(float(x) for x in hinges), self.gripper.deg(float(qpos[self.jaws[0]])))


def actuator_order_ok(model: mujoco.MjModel) -> bool:
    """The actuators are the six servos in `ARM_JOINTS` order (what `ctrl_from_deg` writes)."""
    return tuple(model.actuator(i).name for i in range(model.nu)) == ARM_JOINTS


def ctrl_from_deg(gripper: GripperMap, deg: Sequence[float]) -> npt.NDArray[np.float64]:
    """The six servo angles as actuator controls: radians for the hinges, metres of jaw."""
    return np.array([*np.radians(deg[:5]), gripper.open_m(deg[5])], dtype=np.float64)
