"""Per-arm configuration: joint limits, safety rates, the hand → joint mapping, the servos.

Loaded from a JSON file (`GREENTWIN_ARM_CONFIG_FILE`) or the built-in default of a
low-cost six-servo desk arm (MG996R-class servos). The joints' ranges are the arm's MJCF
(`shared/armmodel/arm.xml`): the default takes them from there and a file may only narrow
them. Every value is in degrees, seconds or degrees per second; the table in docs/arm.md
explains each mapping source.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal, Self

from pydantic import BaseModel, ConfigDict, Field, model_validator

from shared.armmodel.model import joint_ranges_deg
from shared.schemas import ARM_JOINTS

Deg = Annotated[float, Field(ge=-180.0, le=180.0)]
Positive = Annotated[float, Field(gt=0.0)]
Source = Literal["inclination", "lateral", "roll", "pitch", "fingers_mean", "grip", "constant"]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class JointLimits(_Strict):
    """ros2_control-style limits of one joint."""

    min_deg: Deg
    max_deg: Deg
    margin_deg: Annotated[float, Field(ge=0.0, le=30.0)] = 2.0
    max_vel_dps: Positive = Field(description="maximum speed, °/s")
    max_acc_dps2: Positive = Field(description="maximum acceleration, °/s²")
    max_step_deg: Positive = Field(description="largest change one command may make")
    safe_deg: Deg = Field(description="the safe (parking) pose of this joint")

    @model_validator(mode="after")
    def _ordered(self) -> Self:
        lo, hi = self.min_deg + self.margin_deg, self.max_deg - self.margin_deg
        if lo >= hi:
            raise ValueError(f"limits with margin are empty: [{lo}, {hi}]")
        if not lo <= self.safe_deg <= hi:
            raise ValueError(f"safe pose {self.safe_deg} outside [{lo}, {hi}]")
        return self

    @property
    def lo(self) -> float:
        return self.min_deg + self.margin_deg

    @property
    def hi(self) -> float:
        return self.max_deg - self.margin_deg


class JointMap(_Strict):
    """joint = out_lo + (x − in_lo)/(in_hi − in_lo)·(out_hi − out_lo), x clipped to the in range."""

    source: Source
    in_lo: float = 0.0
    in_hi: float = 1.0
    out_lo: Deg = 0.0
    out_hi: Deg = 0.0
    value: Deg = Field(0.0, description="the joint angle when source = constant")

    @model_validator(mode="after")
    def _span(self) -> Self:
        if self.source != "constant" and self.in_hi == self.in_lo:
            raise ValueError("in_lo and in_hi must differ")
        return self


class ServoParams(_Strict):
    """The servo model of one joint: speed limit, dead band, command latency."""

    speed_dps: Positive = 300.0
    dead_band_deg: Annotated[float, Field(ge=0.0, le=10.0)] = 0.5
    latency_s: Annotated[float, Field(ge=0.0, le=1.0)] = 0.015


class ArmConfig(_Strict):
    joints: dict[str, JointLimits]
    mapping: dict[str, JointMap]
    servos: dict[str, ServoParams] = Field(default_factory=dict)
    smoothing: Annotated[float, Field(gt=0.0, le=1.0)] = Field(
        0.5, description="EMA weight of a new glove reading (1 = no smoothing)"
    )
    halt_after_s: Annotated[float, Field(gt=0.0, le=10.0)] = 0.1
    safe_pose_after_s: Annotated[float, Field(gt=0.0, le=3600.0)] = 2.0
    safe_pose_speed_dps: Positive = 15.0
    command_ttl_s: Annotated[float, Field(gt=0.0, le=1.0)] = 0.1
    period_s: Annotated[float, Field(gt=0.0, le=1.0)] = 0.02

    @model_validator(mode="after")
    def _complete(self) -> Self:
        for name, table in (("joints", self.joints), ("mapping", self.mapping)):
            if set(table) != set(ARM_JOINTS):
                raise ValueError(f"{name} must name exactly {ARM_JOINTS}, got {sorted(table)}")
        unknown = set(self.servos) - set(ARM_JOINTS)
        if unknown:
            raise ValueError(f"servos names unknown joints {sorted(unknown)}")
        for j, (lo, hi) in joint_ranges_deg().items():
            lim = self.joints[j]
            if lim.min_deg < lo or lim.max_deg > hi:
                raise ValueError(
                    f"{j}: limits [{lim.min_deg}, {lim.max_deg}] reach beyond the arm's "
                    f"range [{lo}, {hi}] in shared/armmodel/arm.xml"
                )
        if self.safe_pose_after_s <= self.halt_after_s:
            raise ValueError("safe_pose_after_s must be longer than halt_after_s")
        return self

    def limits(self, joint: str) -> JointLimits:
        return self.joints[joint]

    def servo(self, joint: str) -> ServoParams:
        return self.servos.get(joint, ServoParams())

    def safe_pose(self) -> tuple[float, ...]:
        return tuple(self.joints[j].safe_deg for j in ARM_JOINTS)

    @classmethod
    def load(cls, path: Path | None) -> ArmConfig:
        if path is None:
            return DEFAULT
        return cls.model_validate_json(Path(path).read_text())


def _lim(joint: str, vel: float, acc: float, step: float, safe: float) -> JointLimits:
    """The joint's range from the arm's MJCF, the rates and the safe pose from here."""
    lo, hi = joint_ranges_deg()[joint]
    return JointLimits(
        min_deg=lo, max_deg=hi, max_vel_dps=vel, max_acc_dps2=acc, max_step_deg=step, safe_deg=safe
    )


DEFAULT = ArmConfig(
    joints={
        "base": _lim("base", 90, 600, 10, 0),
        "shoulder": _lim("shoulder", 90, 600, 10, 30),
        "elbow": _lim("elbow", 120, 800, 10, 60),
        "wrist_pitch": _lim("wrist_pitch", 120, 800, 10, 0),
        "wrist_roll": _lim("wrist_roll", 120, 800, 10, 0),
        "gripper": _lim("gripper", 180, 1200, 15, 10),
    },
    mapping={
        # The paper (section 4.3): α and β incline the first arm (shoulder), the mean of the
        # five finger angles the second arm (elbow), thumb and index the gripper.
        "shoulder": JointMap(source="inclination", in_lo=-55, in_hi=85, out_lo=-55, out_hi=85),
        "elbow": JointMap(source="fingers_mean", in_lo=0, in_hi=45, out_lo=0, out_hi=110),
        "gripper": JointMap(source="grip", in_lo=0, in_hi=45, out_lo=2, out_hi=65),
        # Left open by the paper: the palm's sideways lean turns the base; the wrist is fixed.
        "base": JointMap(source="lateral", in_lo=-60, in_hi=60, out_lo=-80, out_hi=80),
        "wrist_pitch": JointMap(source="constant", value=0),
        "wrist_roll": JointMap(source="constant", value=0),
    },
)
