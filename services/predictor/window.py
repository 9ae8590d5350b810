"""Per-glove window of the last w samples (pure logic, no I/O).

Sequence rules (docs/predictor.md):
- `seq` = newest + 1: appended.
- `seq` ≤ newest: a duplicate or a late (out-of-order) sample; it is dropped and counted: the
  newer samples were already used, and a window is never reordered after the fact.
- `seq` > newest + 1: a gap; the window starts over from this sample (no interpolation). Until
  it holds w samples again the service answers with hold-last, named "hold".
- `seq` more than `restart_gap` below the newest: the glove restarted; the window starts over.

Roll is unwrapped sample to sample (the live roll is wrapped to ±180° by atan2) so that the
window is continuous, as in the training data.
"""

from __future__ import annotations

from collections import deque
from enum import Enum

import numpy as np
import numpy.typing as npt

from services.predictor.data import ROLL, WINDOW, wrap_deg

F64 = npt.NDArray[np.float64]


class Push(Enum):
    APPENDED = "appended"
    DUPLICATE = "duplicate"
    OUT_OF_ORDER = "out_of_order"
    GAP = "gap"
    RESTART = "restart"


class GloveWindow:
    def __init__(self, w: int = WINDOW, restart_gap: int = 500) -> None:
        self.w = w
        self.restart_gap = restart_gap
        self._rows: deque[F64] = deque(maxlen=w)
        self.newest_seq: int | None = None
        self.newest_t_ns = 0

    def push(self, seq: int, t_ns: int, angles: F64) -> Push:
        a = np.asarray(angles, np.float64).copy()
        if self.newest_seq is not None:
            if seq == self.newest_seq:
                return Push.DUPLICATE
            if seq < self.newest_seq:
                if self.newest_seq - seq <= self.restart_gap:
                    return Push.OUT_OF_ORDER
                self._restart(seq, t_ns, a)
                return Push.RESTART
            if seq > self.newest_seq + 1:
                self._restart(seq, t_ns, a)
                return Push.GAP
            prev = self._rows[-1][ROLL]
            a[ROLL] = prev + float(wrap_deg(a[ROLL] - prev))
            self._rows.append(a)
            self.newest_seq, self.newest_t_ns = seq, t_ns
            return Push.APPENDED
        self._restart(seq, t_ns, a)
        return Push.APPENDED

    def _restart(self, seq: int, t_ns: int, a: F64) -> None:
        self._rows.clear()
        self._rows.append(a)
        self.newest_seq, self.newest_t_ns = seq, t_ns

    @property
    def full(self) -> bool:
        return len(self._rows) == self.w

    def __len__(self) -> int:
        return len(self._rows)

    def array(self, *, padded: bool = False) -> F64:
        """The window (n, 7) in degrees, oldest first, roll continuous; `padded`: (w, 7), a
        short window (after a start or a gap) led by copies of its oldest sample."""
        rows = np.stack(list(self._rows))
        if padded and len(rows) < self.w:
            rows = np.concatenate([np.repeat(rows[:1], self.w - len(rows), axis=0), rows])
        return rows

    def newest(self) -> F64:
        return self._rows[-1].copy()
