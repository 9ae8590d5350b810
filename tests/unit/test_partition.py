"""Which shard serves a glove: its home shard while live, else a stable live one."""

from __future__ import annotations

from collections import Counter

from shared.partition import owner, shard_of


def test_a_glove_stays_home_while_its_shard_is_live() -> None:
    gloves = [f"g{i}" for i in range(200)]
    for g in gloves:
        assert owner(g, 4, {0, 1, 2, 3}) == shard_of(g, 4)
    counts = Counter(shard_of(g, 4) for g in gloves)
    assert min(counts.values()) > 30  # CRC-32 spreads the ids


def test_a_lost_shards_gloves_spread_over_the_live_ones_and_come_back() -> None:
    gloves = [f"g{i}" for i in range(400)]
    lost = [g for g in gloves if shard_of(g, 4) == 2]
    moved = Counter(owner(g, 4, {0, 1, 3}) for g in lost)
    assert set(moved) == {0, 1, 3} and min(moved.values()) > 10  # shared, not dumped on one
    for g in gloves:
        if shard_of(g, 4) != 2:
            assert owner(g, 4, {0, 1, 3}) == shard_of(g, 4)  # nobody else's glove moves
    assert [owner(g, 4, {0, 1, 3}) for g in lost] == [owner(g, 4, {0, 1, 3}) for g in lost]
    assert all(owner(g, 4, {0, 1, 2, 3}) == 2 for g in lost)  # back home when it returns
    assert owner("g1", 4, set()) is None


async def test_a_status_older_than_the_one_taken_is_ignored() -> None:
    """A late will of a connect the peer gave up on must not take a live shard away."""
    from shared.partition import GlovePartition
    from shared.schemas import ServiceStatus

    class FakeBus:
        identity = "predictor"

        def subscribe(self, *a: object, **k: object) -> str:
            return "f"

        def unsubscribe(self, f: str) -> None:
            pass

    part = GlovePartition(FakeBus(), 0, 2, handler=None)  # type: ignore[arg-type]

    def status(state: str, t_ns: int) -> ServiceStatus:
        return ServiceStatus(service="predictor", instance="1of2", state=state, t_ns=t_ns)  # type: ignore[arg-type]

    params = {"service": "predictor", "instance": "1of2"}
    await part._on_peer(status("online", 2_000), params)
    assert part.live == {0, 1}
    await part._on_peer(status("offline", 1_000), params)  # stamped before the online
    assert part.live == {0, 1}
    await part._on_peer(status("offline", 3_000), params)
    assert part.live == {0}
