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


class GloveOnline(Message):
    """Retained on glove/{glove}/online: a glove is being served (its id, for shards to learn)."""

    v: Literal[1] = SCHEMA_VERSION
    glove: Ident
    state: Literal["online", "offline"]
    t_ns: TimestampNs
