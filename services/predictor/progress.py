"""A progress bar on a terminal, plain lines otherwise (logs, CI, pipes).

No dependency: one line redrawn with `\\r` when the stream is a tty; otherwise a line at
every tenth of the way (and at the end), so a log shows progress without a flood.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    def __init__(self, total: int, label: str, stream: TextIO | None = None) -> None:
        self.total = max(1, total)
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.done = 0
        self.t0 = time.perf_counter()
        self._last_tenth = -1
        self._last_draw = 0.0

    def update(self, n: int = 1, note: str = "") -> None:
        self.done = min(self.total, self.done + n)
        frac = self.done / self.total
        elapsed = time.perf_counter() - self.t0
        eta = elapsed / frac - elapsed if frac > 0 else 0.0
        if self.tty:
            now = time.perf_counter()
            if now - self._last_draw < 0.1 and self.done < self.total:
                return
            self._last_draw = now
            bar = "#" * int(30 * frac)
            self.stream.write(
                f"\r{self.label} [{bar:<30}] {100 * frac:5.1f}% {self.done}/{self.total}"
                f" {elapsed:.0f}s eta {eta:.0f}s {note[:30]:<30}"
            )
            if self.done >= self.total:
                self.stream.write("\n")
            self.stream.flush()
            return
        tenth = int(10 * frac)
        if tenth > self._last_tenth:
            self._last_tenth = tenth
            self.stream.write(
                f"{self.label}: {self.done}/{self.total} ({100 * frac:.0f} %), {elapsed:.1f} s"
                f"{', ' + note if note else ''}\n"
            )
            self.stream.flush()
