"""The arm's safety state on local disk: the e-stop latch and the mode, across restarts.

The broker keeps retained messages in memory and saves them every so often; a broker crash
can lose an acknowledged e-stop, and a commander that restarts then would follow the glove
again. The commander therefore writes each change here (atomically: write, fsync, rename)
before it acts on it, reads it back at start, and re-asserts an engaged latch on the bus.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from shared.logs import event
from shared.schemas import Mode

log = logging.getLogger("greentwin.arm")


class Latch(BaseModel):
    """What survives a restart. Stamps are the messages' own `t_ns` (publisher's clock)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    estop: bool = False
    estop_by: str = ""
    estop_reason: str = ""
    estop_t_ns: int = Field(0, ge=0, description="stamp of the engage message")
    reset_t_ns: int = Field(0, ge=0, description="stamp of the last accepted reset")
    mode: Mode | None = None
    mode_t_ns: int = Field(0, ge=0)
    mode_version: int = Field(0, ge=0)


class LatchStore:
    """One JSON file per site and arm."""

    def __init__(self, directory: Path, site: str, arm: str) -> None:
        self.path = directory / f"{site}.{arm}.latch.json"

    def load(self) -> Latch:
        try:
            return Latch.model_validate_json(self.path.read_bytes())
        except FileNotFoundError:
            return Latch()
        except (OSError, ValidationError, ValueError) as exc:
            # An unreadable latch is treated as engaged: safe until an operator resets it.
            event(log, logging.ERROR, "latch_unreadable", path=str(self.path), error=str(exc))
            return Latch(estop=True, estop_by="arm_commander", estop_reason="latch file unreadable")

    def save(self, latch: Latch) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(".tmp")
        data = json.dumps(latch.model_dump(), sort_keys=True).encode()
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        try:
            os.write(fd, data)
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, self.path)
        with contextlib.suppress(OSError):  # the rename itself durable where the FS allows
            dfd = os.open(self.path.parent, os.O_RDONLY)
            try:
                os.fsync(dfd)
            finally:
                os.close(dfd)
