"""Which gloves one shard of a service serves, and the subscriptions that follow from it.

A shard subscribes to the samples of its own gloves only, so N shards do N times the work
instead of each decoding every sample and dropping most. It learns the glove ids from the
retained `glove/{g}/online` topic and the live shards of its service from their retained
status (`status/{user}/{instance}`, instances `0of2`, `1of2`, ...). A glove belongs to shard
`crc32(glove) % n` while that shard is online; while it is not, the live shards share its
gloves by rendezvous hashing, and give them back when it returns (a shard that takes a glove
over starts with an empty window and holds until the window is full).
"""

from __future__ import annotations

import logging
import re
import zlib
from collections.abc import Awaitable, Callable, Mapping
from typing import Any

from shared.logs import event
from shared.mqtt import Bus
from shared.schemas import GloveOnline, ServiceStatus
from shared.topics import GLOVE_ONLINE, GLOVE_SAMPLE, STATUS

log = logging.getLogger("greentwin.partition")
_INSTANCE = re.compile(r"^(\d+)of(\d+)$")
SampleHandler = Callable[[Any, Mapping[str, str]], Awaitable[None]]


def shard_of(glove: str, n: int) -> int:
    """A stable shard for a glove id (CRC-32, the same in every process and run)."""
    return zlib.crc32(glove.encode()) % n


def owner(glove: str, n: int, live: set[int]) -> int | None:
    """The shard that serves `glove`: its own while it is live, else a live one chosen by
    rendezvous hashing (stable while the live set does not change)."""
    home = shard_of(glove, n)
    if home in live:
        return home
    if not live:
        return None
    return max(live, key=lambda i: zlib.crc32(f"{glove}/{i}".encode()))


class GlovePartition:
    """Keeps `bus`'s glove-sample subscriptions to the gloves shard `index` of `n` owns."""

    def __init__(
        self,
        bus: Bus,
        index: int,
        n: int,
        handler: SampleHandler,
        *,
        in_order: bool = False,
        on_stale: SampleHandler | None = None,
    ) -> None:
        self.bus = bus
        self.index, self.n = index, n
        self.handler = handler
        self.in_order = in_order  # the subscriptions' options (`Bus.subscribe`)
        self.on_stale = on_stale
        self.gloves: set[str] = set()
        self.live: set[int] = {index}
        self.owned: dict[str, str] = {}  # glove → its subscription filter
        self._said: dict[int, int] = {}  # peer shard → t_ns of the newest status taken

    def register(self) -> None:
        self.bus.subscribe(GLOVE_ONLINE, self._on_glove)
        self.bus.subscribe(STATUS, self._on_peer, service=self.bus.identity)

    async def _on_glove(self, msg: GloveOnline, params: Mapping[str, str]) -> None:
        if msg.state == "online":
            self.gloves.add(msg.glove)
        else:
            self.gloves.discard(msg.glove)
        self.rebalance()

    async def _on_peer(self, msg: ServiceStatus, params: Mapping[str, str]) -> None:
        m = _INSTANCE.match(params["instance"])
        if m is None or int(m.group(2)) != self.n:
            return  # not a shard of this partitioning
        i = int(m.group(1))
        if i == self.index:
            return  # ourselves: always live while we run
        if msg.t_ns < self._said.get(i, 0):
            return  # older than what the peer last said (a late will of an abandoned connect)
        self._said[i] = msg.t_ns
        (self.live.add if msg.state == "online" else self.live.discard)(i)
        self.rebalance()

    def rebalance(self) -> None:
        want = {g for g in self.gloves if owner(g, self.n, self.live) == self.index}
        for g in sorted(want - set(self.owned)):
            self.owned[g] = self.bus.subscribe(
                GLOVE_SAMPLE,
                self.handler,
                glove=g,
                in_order=self.in_order,
                on_stale=self.on_stale,
            )
        for g in sorted(set(self.owned) - want):
            self.bus.unsubscribe(self.owned.pop(g))
        event(
            log,
            logging.DEBUG,
            "partition",
            shard=f"{self.index}of{self.n}",
            live=sorted(self.live),
            owned=len(self.owned),
        )
