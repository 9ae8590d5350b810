"""Forward kinematics of the hand through Eq. (4): pure functions, no I/O.

Frame of the hand (metres): x across the palm (thumb side negative), y along the fingers,
z out of the back of the hand. The glove measures no yaw, so RM = Rz(0)·Ry(palm_y)·Rx(palm_x):
each tilt of Algorithm 1 is applied about the axis it was measured about (docs/twin.md).
A finger flexes about the palm's x axis; its middle joint bends as far again as its base
(one flex sensor per finger cannot tell the two apart).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from shared.handmath import FloatArray, rot_x, rotation_matrix
from shared.schemas import FINGERS, HandAngles, HandPose

# Base of each finger on the palm, and its two segment lengths (proximal, distal).
FINGER_BASES: dict[str, tuple[float, float, float]] = {
    "thumb": (-0.045, 0.010, 0.0),
    "index": (-0.027, 0.090, 0.0),
    "middle": (-0.009, 0.095, 0.0),
    "ring": (0.009, 0.090, 0.0),
    "little": (0.027, 0.080, 0.0),
}
FINGER_SEGMENTS: dict[str, tuple[float, float]] = {
    "thumb": (0.035, 0.030),
    "index": (0.045, 0.030),
    "middle": (0.050, 0.032),
    "ring": (0.046, 0.030),
    "little": (0.036, 0.025),
}


def palm_rotation(hand: HandAngles, yaw_deg: float = 0.0) -> FloatArray:
    """Eq. (4) with α = yaw (not measured, 0), β = palm_y (pitch), γ = palm_x (roll)."""
    return rotation_matrix(
        math.radians(yaw_deg), math.radians(hand.palm_y), math.radians(hand.palm_x)
    )


def finger_points(rm: FloatArray, name: str, flex_deg: float) -> tuple[FloatArray, ...]:
    """Base, middle joint and tip of one finger in the world frame (palm at the origin)."""
    base = np.asarray(FINGER_BASES[name], dtype=np.float64)
    l1, l2 = FINGER_SEGMENTS[name]
    flex = math.radians(flex_deg)
    # Flexion curls the finger toward the palm side (−z): a negative rotation about x.
    proximal = rot_x(-flex) @ np.array([0.0, l1, 0.0])
    distal = rot_x(-2.0 * flex) @ np.array([0.0, l2, 0.0])
    middle = base + proximal
    tip = middle + distal
    return tuple(rm @ p for p in (base, middle, tip))


def hand_pose(hand: HandAngles) -> HandPose:
    """The palm's rotation matrix and the joints of the five fingers."""
    return hand_poses([hand])[0]


_BASES = np.array([FINGER_BASES[n] for n in FINGERS])  # (5, 3)
_L1 = np.array([FINGER_SEGMENTS[n][0] for n in FINGERS])
_L2 = np.array([FINGER_SEGMENTS[n][1] for n in FINGERS])


def hand_poses(hands: Sequence[HandAngles]) -> list[HandPose]:
    """`hand_pose` of many hands in one numpy pass: what `finger_points` does for each finger
    under `palm_rotation`, for every hand at once. The twin builds one pose per hand and
    sample (a hundred gloves: thousands a second); one small numpy array per point cost
    ~330 µs a hand, this ~15 µs. The values are bounded by construction (rotation entries in
    [-1, 1], points within 0.2 m), so the models are built without re-validation."""
    if not hands:
        return []
    a = np.radians(
        np.array(
            [[h.thumb, h.index, h.middle, h.ring, h.little, h.palm_x, h.palm_y] for h in hands]
        )
    )
    flex, gamma, beta = a[:, :5], a[:, 5], a[:, 6]
    cb, sb, cg, sg = np.cos(beta), np.sin(beta), np.cos(gamma), np.sin(gamma)
    zero = np.zeros_like(cb)
    # RM = Rz(0)·Ry(β)·Rx(γ), one 3×3 per hand.
    rm = np.stack([cb, sb * sg, sb * cg, zero, cg, -sg, -sb, cb * sg, cb * cg], axis=1).reshape(
        -1, 3, 3
    )
    n = len(hands)
    pts = np.empty((n, 5, 3, 3))
    pts[:, :, :, 0] = _BASES[None, :, 0, None]
    pts[:, :, 0, 1] = _BASES[None, :, 1]
    pts[:, :, 0, 2] = _BASES[None, :, 2]
    # rot_x(−θ)·(0, l, 0) = (0, l·cos θ, −l·sin θ); the middle joint bends as far again.
    pts[:, :, 1, 1] = pts[:, :, 0, 1] + _L1 * np.cos(flex)
    pts[:, :, 1, 2] = pts[:, :, 0, 2] - _L1 * np.sin(flex)
    pts[:, :, 2, 1] = pts[:, :, 1, 1] + _L2 * np.cos(2.0 * flex)
    pts[:, :, 2, 2] = pts[:, :, 1, 2] - _L2 * np.sin(2.0 * flex)
    world = np.einsum("hij,hfpj->hfpi", rm, pts).round(6).tolist()
    flat = np.clip(rm.reshape(n, 9), -1.0, 1.0).tolist()
    return [
        HandPose.model_construct(
            palm_rotation=tuple(flat[i]),
            fingers=tuple(tuple(tuple(p) for p in finger) for finger in world[i]),
        )
        for i in range(n)
    ]
