"""What each consumer showed or commanded, and for which instant (pure; the same-instant
measure's input, recorded by the probe and scored by `services/stack/same_instant.py`).

Input adapters that prefer the consumers' own fields and fall back on what older messages
carry:

- a twin state's hand: `HandView.shown_hand` for the instant `shown_for_ns` when the twin
  sends them; else the hand it names in `shown` ("real" or "predicted") for the state's
  `t_ns`. "raw" is always `real`, the newest real sample the twin had.
- an arm command: `t_reach_ns` (when the arm is expected to reach it), `aim` (the joints the
  commander mapped from the hand it used, before limits) and `aim_raw` (mapped from the newest
  real sample) when the commander sends them; else only the command's `t_ns`, its joints and
  the glove_ingest hop it carries (which sample it acted on), and the scorer derives the rest.

Fields are read with `getattr`, so messages from before they existed go through unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

from shared.schemas import ARM_JOINTS, JOINTS

Source = Literal["fields", "derived"]
INGEST = "glove_ingest"


def _angles(hand: Any) -> tuple[float, ...]:
    return tuple(float(getattr(hand, j)) for j in JOINTS)


def _joints(j: Any) -> tuple[float, ...] | None:
    return None if j is None else tuple(float(getattr(j, n)) for n in ARM_JOINTS)


@dataclass(frozen=True)
class ShownView:
    """One hand of one twin state: what it showed, for which instant (the twin's clock)."""

    glove: str
    seq: int | None  # real_seq: the newest real sample the twin had
    t_ns: int
    shown: tuple[float, ...]
    raw: tuple[float, ...] | None
    source: Source
    base_lag_ms: float | None = None  # real sample − the trajectory's base (ms), if known


def twin_views(state: Any) -> list[ShownView]:
    """Every hand the state shows (a hand showing nothing is left out)."""
    out: list[ShownView] = []
    for hand in state.hands:
        raw = _angles(hand.real) if hand.real is not None else None
        shown_hand = getattr(hand, "shown_hand", None)
        if shown_hand is not None:
            shown_for = getattr(hand, "shown_for_ns", None)
            t = int(shown_for) if shown_for is not None else int(state.t_ns)
            base = getattr(hand, "predicted_t_sense_ns", None)
            real_t = getattr(hand, "real_t_sense_ns", None)
            has_points = bool(getattr(hand, "trajectory", ()))
            lag = None
            if base is not None and real_t is not None and has_points:
                lag = (int(real_t) - int(base)) / 1e6
            view = ShownView(hand.glove, hand.real_seq, t, _angles(shown_hand), raw, "fields", lag)
            out.append(view)
            continue
        if hand.shown == "predicted" and hand.predicted is not None:
            shown = _angles(hand.predicted)
        elif hand.shown == "real" and raw is not None:
            shown = raw
        else:
            continue
        out.append(ShownView(hand.glove, hand.real_seq, int(state.t_ns), shown, raw, "derived"))
    return out


@dataclass(frozen=True)
class CommandView:
    """One arm command, on the commander's clock."""

    arm: str
    seq: int
    t_ns: int
    t_reach_ns: int | None
    source: str  # glove, twin, watchdog, safe_pose
    joints: tuple[float, ...]
    aim: tuple[float, ...] | None
    aim_raw: tuple[float, ...] | None
    ingest_tx_ns: int | None  # the glove_ingest hop of the sample it acted on, if it carries one


def command_view(cmd: Any) -> CommandView:
    t_reach = getattr(cmd, "t_reach_ns", None)
    ingest = next((h for h in cmd.hops if h.service == INGEST), None)
    return CommandView(
        arm=cmd.arm,
        seq=int(cmd.seq),
        t_ns=int(cmd.t_ns),
        t_reach_ns=None if t_reach is None else int(t_reach),
        source=str(cmd.source),
        joints=_joints(cmd.joints) or (),
        aim=_joints(getattr(cmd, "aim", None)),
        aim_raw=_joints(getattr(cmd, "aim_raw", None)),
        ingest_tx_ns=None if ingest is None else int(ingest.tx_ns),
    )
