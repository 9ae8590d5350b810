"""Service availability: retained `online`, last will `offline`."""

from __future__ import annotations

from typing import Literal

from shared.schemas._base import SCHEMA_VERSION, Ident, Message, TimestampNs


class ServiceStatus(Message):
    v: Literal[1] = SCHEMA_VERSION
    service: Ident
    instance: Ident = "main"
    state: Literal["online", "offline"]
    t_ns: TimestampNs
    version: str = ""
