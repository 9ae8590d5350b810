"""Safety as pure logic (no I/O, no clock of its own: callers pass `now` in seconds).

Modelled on ros2_control's joint limits and MoveIt Servo: a target is clamped into the joint
limits less a margin, then each command moves a joint by at most `max_step_deg`, at most
`max_vel_dps`·dt, with an acceleration of at most `max_acc_dps2` and never faster than it can
still stop at the target. Glove noise is smoothed by an exponential moving average first.

`Supervisor` owns the watchdog (halt after `halt_after_s` of silence, drive slowly to the safe
pose after `safe_pose_after_s`), the latched emergency stop and the expiry check.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

from services.arm_commander.config import ArmConfig
from shared.schemas import ARM_JOINTS

Joints = tuple[float, ...]
Phase = Literal["idle", "ok", "halted", "safe_pose", "estop"]


def clamp_to_limits(target: Sequence[float], config: ArmConfig) -> tuple[Joints, dict[str, str]]:
    """Joint limits with their margin; `changes` says what was clamped and why."""
    out: list[float] = []
    changes: dict[str, str] = {}
    for j, x in zip(ARM_JOINTS, target, strict=True):
        lim = config.limits(j)
        y = min(max(x, lim.lo), lim.hi)
        if y != x:
            side = "max" if x > lim.hi else "min"
            changes[j] = (
                f"{x:.2f} beyond {side} {y:.2f} "
                f"(limits {lim.min_deg:g}..{lim.max_deg:g}, margin {lim.margin_deg:g})"
            )
        out.append(y)
    return tuple(out), changes


@dataclass
class Smoother:
    """EMA of the glove's targets: y ← y + a·(x − y); `a` = 1 passes readings through.

    One step per glove sample: `again=True` redoes the last step with a new input (the same
    sample's target re-aimed at a later instant) instead of taking another one, so the
    smoothing does not depend on how many commands a sample gets.
    """

    weight: float
    _y: list[float] | None = None
    _before: list[float] | None = None  # the state before the last step
    _stepped: bool = False

    def __call__(self, x: Sequence[float], *, again: bool = False) -> Joints:
        if not (again and self._stepped):
            self._before, self._stepped = self._y, True
        base = self._before
        if base is None:
            self._y = list(x)
        else:
            self._y = [y + self.weight * (v - y) for y, v in zip(base, x, strict=True)]
        return tuple(self._y)

    def reset(self) -> None:
        self._y, self._before, self._stepped = None, None, False


@dataclass
class Motion:
    """Where the commanded arm is and how fast it moves (the limiter's memory)."""

    pos: Joints
    vel: Joints = field(default_factory=lambda: (0.0,) * len(ARM_JOINTS))


def step_towards(
    goal: Sequence[float],
    motion: Motion,
    dt: float,
    config: ArmConfig,
    *,
    speed_cap_dps: float | None = None,
) -> tuple[Motion, dict[str, str]]:
    """One command from `motion` towards `goal` (already inside the limits).

    Returns the new motion and, per joint that could not reach the goal in this step, which
    rule held it back (step, velocity, acceleration).
    """
    dt = max(dt, 1e-4)
    pos: list[float] = []
    vel: list[float] = []
    held: dict[str, str] = {}
    for j, g, p, v0 in zip(ARM_JOINTS, goal, motion.pos, motion.vel, strict=True):
        lim = config.limits(j)
        delta = g - p
        want = delta / dt
        dv = lim.max_acc_dps2 * dt
        caps = {
            "step": lim.max_step_deg / dt,
            "velocity": lim.max_vel_dps
            if speed_cap_dps is None
            else min(lim.max_vel_dps, speed_cap_dps),
            # Slow enough to still brake to a stop at the goal: this step's travel v·dt
            # plus the braking distance v²/(2a) must fit in what is left.
            "acceleration": lim.max_acc_dps2
            * (-dt + math.sqrt(dt * dt + 2 * abs(delta) / lim.max_acc_dps2)),
        }
        rule, cap = min(caps.items(), key=lambda kv: kv[1])
        v = max(-cap, min(cap, want))
        if abs(v - v0) > dv:  # the acceleration limit is hard; a moving goal may be overshot
            v = v0 + math.copysign(dv, v - v0)
            rule = "acceleration"
        nxt = p + v * dt
        if (g - p) * (g - nxt) < 0.0 and abs(want - v0) <= dv:
            nxt, v = g, want  # land on the goal when the limit allows it
        if nxt < lim.lo or nxt > lim.hi:  # the joint limits win over everything
            nxt = min(max(nxt, lim.lo), lim.hi)
            v = (nxt - p) / dt
        if abs(g - nxt) > 1e-9:
            held[j] = rule
        pos.append(nxt)
        vel.append(v)
    return Motion(tuple(pos), tuple(vel)), held


@dataclass
class Supervisor:
    """Watchdog, latched e-stop and expiry. Times are seconds on one monotonic clock."""

    config: ArmConfig
    last_input_s: float | None = None
    estop: bool = False
    estop_by: str = ""
    estop_reason: str = ""

    def input_arrived(
        self, now: float, valid_until: float | None = None, sensed_at: float | None = None
    ) -> bool:
        """A fresh input; False (and ignored) while the e-stop is latched.

        The silence is counted from when the input was sensed (`sensed_at`, on this clock),
        not from when it arrived: a late sample does not buy the arm time. `valid_until`
        extends the watchdog for an input that stays valid (a twin target until its expiry).
        """
        if self.estop:
            return False
        base = now if sensed_at is None else min(now, sensed_at)
        last = max(base, valid_until) if valid_until is not None else base
        self.last_input_s = last if self.last_input_s is None else max(self.last_input_s, last)
        return True

    def phase(self, now: float) -> Phase:
        if self.estop:
            return "estop"
        if self.last_input_s is None:
            return "idle"
        silent = now - self.last_input_s
        if silent >= self.config.safe_pose_after_s:
            return "safe_pose"
        if silent >= self.config.halt_after_s:
            return "halted"
        return "ok"

    def engage(self, by: str, reason: str) -> None:
        self.estop, self.estop_by, self.estop_reason = True, by, reason

    def reset(self, by: str, reason: str) -> str | None:
        """Release the latch; returns why not, or None. Old inputs are not resumed."""
        if not self.estop:
            return None
        if not by.strip() or not reason.strip():
            return "an e-stop reset needs the actor (by) and a reason"
        self.estop, self.estop_by, self.estop_reason = False, by, reason
        self.last_input_s = None  # the arm stays put until a new input arrives
        return None


def expired(expires_ns: int, now_ns: int) -> bool:
    """Commands are never executed late: at or past their expiry they are dropped."""
    return now_ns >= expires_ns
