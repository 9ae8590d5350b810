"""The MJCF is the arm the project had: the page's chain (twin.js before this model), its
limits, MG996R-class servos."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from pydantic import ValidationError

from services.arm_commander.config import DEFAULT, ArmConfig
from services.arm_commander.physics_arm import PhysicsArm
from shared.armmodel.model import QposMap, arm_model, joint_ranges_deg
from shared.armmodel.scene import Scene, default_scene
from shared.armmodel.world import build_world

# The arm as twin.js drew it before it read the MJCF: root at (-0.12, 0.05, 0); base group
# 0.04 up, turning about z; shoulder 0.03 above it, then links of 0.105, 0.098 and 0.04 m,
# each joint about x; the wrist roll about z; jaws 0.05 long, each opened 0.004 + 0.02·g/90.
ROOT = np.array([-0.12, 0.05, 0.0])


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def page_chain(deg: tuple[float, ...]) -> dict[str, np.ndarray]:
    """World positions of each joint's frame, the grip point and the jaws' centres."""
    base, sh, el, wp, wr, grip = deg
    d = math.radians
    up = lambda h: np.array([0.0, 0.0, h])  # noqa: E731
    pts: dict[str, np.ndarray] = {}
    p, r = ROOT + up(0.04), _rz(d(base))
    pts["base"] = p
    p = p + r @ up(0.03)
    r = r @ _rx(d(sh))
    pts["shoulder"] = p
    p = p + r @ up(0.105)
    r = r @ _rx(d(el))
    pts["elbow"] = p
    p = p + r @ up(0.098)
    r = r @ _rx(d(wp))
    pts["wrist_pitch"] = p
    p = p + r @ up(0.04)
    r = r @ _rz(d(wr))
    pts["wrist_roll"] = p
    pts["grip"] = p + r @ up(0.05)
    open_m = 0.004 + 0.02 * min(max(grip, 0), 90) / 90
    pts["jaw_left"] = p + r @ np.array([-open_m, 0, 0.025])
    pts["jaw_right"] = p + r @ np.array([open_m, 0, 0.025])
    return pts


def test_the_mjcf_matches_the_pages_arm_within_a_tenth_of_a_millimetre() -> None:
    m = build_world(default_scene())
    d = mujoco.MjData(m)
    qmap = QposMap(m)
    lim = joint_ranges_deg()
    rng = np.random.default_rng(14)
    worst = 0.0
    for _ in range(300):
        deg = tuple(float(rng.uniform(*lim[j])) for j in lim)
        qmap.write(d.qpos, deg)
        mujoco.mj_kinematics(m, d)
        want = page_chain(deg)
        for name, p in want.items():
            got = d.geom(name).xpos if name.startswith("jaw") else d.site(name).xpos
            worst = max(worst, float(np.linalg.norm(got - p)))
    assert worst < 1e-4, f"worst {worst * 1000:.4f} mm"
    # and the joint axes: shoulder, elbow, wrist pitch about x; base and wrist roll about z
    axes = {n: tuple(arm_model().joint(n).axis) for n in lim if n != "gripper"}
    assert axes == {
        "base": (0, 0, 1),
        "shoulder": (1, 0, 0),
        "elbow": (1, 0, 0),
        "wrist_pitch": (1, 0, 0),
        "wrist_roll": (0, 0, 1),
    }


def test_the_commanders_limits_are_the_mjcfs_ranges() -> None:
    ranges = joint_ranges_deg()
    assert {j: (lim.min_deg, lim.max_deg) for j, lim in DEFAULT.joints.items()} == ranges
    assert ranges["elbow"] == (-10.0, 120.0) and ranges["gripper"] == (0.0, 70.0)
    wider = DEFAULT.model_dump()
    wider["joints"]["elbow"]["max_deg"] = 150.0
    with pytest.raises(ValidationError, match=r"elbow: limits \[-10.0, 150.0\] reach beyond"):
        ArmConfig.model_validate(wider)


def test_servos_are_mg996r_class_stall_torque_and_speed() -> None:
    m = arm_model()
    for j in range(5):
        assert tuple(m.actuator_forcerange[j]) == (-1.08, 1.08)  # 11 kg·cm at 6 V
    # No-load speed: the wrist roll (no gravity load about its axis) told to turn 80°.
    free = Scene(name="empty", floor_z=-5.0)
    arm = PhysicsArm(free, (0, 0, 0, 0, 0, 10), latency_s=0.0)
    arm.command(0.0, (0, 0, 0, 0, 80, 10))
    prev, peak, t = 0.0, 0.0, 0.0
    while t < 0.5:
        t += 0.01
        now = arm.advance(t)[4]
        peak = max(peak, (now - prev) / 0.01)
        prev = now
    assert 350 < peak < 440, peak  # 0.14 s/60° = 428 °/s, less the acceleration
    assert abs(prev - 80) < 1.0
    assert arm.steps == 250  # 2 ms fixed steps


def test_gravity_and_torque_limits_the_simulated_arm() -> None:
    """Leaning out, the shoulder sags a little under the arm's weight (a servo's
    proportional band), further down; the elbow, carrying less, sags less."""
    arm = PhysicsArm(Scene(name="empty", floor_z=-5.0), (0, 60, 0, 0, 0, 10), latency_s=0.0)
    arm.advance(0.0)
    pos = arm.advance(1.0)
    assert 0.1 < pos[1] - 60 < 3.0, pos
    assert 0.0 < pos[2] < pos[1] - 60, pos
