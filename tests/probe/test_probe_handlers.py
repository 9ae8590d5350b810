"""The probe's handlers called directly (no broker): what it rejects, and that it counts it."""

from __future__ import annotations

import csv
from pathlib import Path

from services.latency_probe import metrics
from services.latency_probe.service import Probe
from services.latency_probe.settings import ProbeSettings
from shared.mqtt import Bus
from shared.schemas import (
    ArmCommand,
    ArmJoints,
    GloveSample,
    HandAngles,
    HandView,
    Hop,
    TwinState,
    now_ns,
)
from shared.settings import BusSettings

HAND = HandAngles(thumb=10, index=20, middle=30, ring=40, little=45, palm_x=-12.5, palm_y=80)


def count(topic: str, reason: str) -> float:
    return float(metrics.REJECTED.labels(topic, reason)._value.get())


def sample(
    glove: str, seq: int, hop_shift_ms: float = 0.0, service: str = "glove_ingest"
) -> GloveSample:
    t = now_ns() - 5_000_000
    tx = t + int(hop_shift_ms * 1e6)
    hop = Hop(service=service, rx_ns=t, tx_ns=max(tx, t))
    return GloveSample(glove=glove, seq=seq, t_sense_ns=t, hand=HAND, source="replay", hops=(hop,))


def probe(**kw: object) -> Probe:
    return Probe(Bus("test", BusSettings()), ProbeSettings(metrics_port=0, **kw))  # type: ignore[arg-type]


async def test_duplicates_impossible_stamps_and_unknown_clocks_are_rejected() -> None:
    p = probe(host_of={"glove_ingest": "edge"}, peers=["edge"])
    before = count("glove_sample", "clock_unknown")
    await p.on_sample(sample("h1", 1), {})  # no ping answered by "edge" yet
    assert count("glove_sample", "clock_unknown") == before + 1
    assert not p.link_track.one_way_ms

    p = probe()
    await p.on_sample(sample("h2", 1), {})
    assert len(p.link_track.one_way_ms) == 1
    dup = count("glove_sample", "duplicate")
    await p.on_sample(sample("h2", 1), {})
    assert count("glove_sample", "duplicate") == dup + 1
    neg = count("glove_sample", "negative_delay")
    await p.on_sample(sample("h2", 2, hop_shift_ms=50.0), {})  # published 45 ms in the future
    assert count("glove_sample", "negative_delay") == neg + 1
    assert len(p.link_track.one_way_ms) == 1


async def test_glove_ids_are_bounded() -> None:
    p = probe(max_gloves=2)
    before = count("glove_sample", "too_many_gloves")
    for g in ("a", "b", "c", "d"):
        await p.on_sample(sample(g, 0), {})
    assert sorted(p.gloves) == ["a", "b"]
    assert count("glove_sample", "too_many_gloves") == before + 2


async def test_twin_states_and_arm_commands_are_recorded_for_the_same_instant_measure(
    tmp_path: Path,
) -> None:
    p = probe(record_dir=str(tmp_path))
    s = sample("glove1", 41)
    await p.on_sample(s, {})
    view = HandView(glove="glove1", real=HAND, real_seq=41, shown="real")
    state = TwinState(version=1, t_ns=now_ns(), mode="Real2Digital", hands=(view,))
    await p.on_twin(state, {})
    j = ArmJoints(base=1, shoulder=2, elbow=3, wrist_pitch=0, wrist_roll=0, gripper=4)
    t = now_ns()
    hops = (*s.hops, Hop(service="arm_commander", rx_ns=t, tx_ns=t))
    cmd = ArmCommand(
        arm="arm1", seq=3, joints=j, t_ns=t, expires_ns=t + 10**8, source="glove", hops=hops
    )
    await p.on_arm_command(cmd, {})
    p.rec.close()
    with (tmp_path / "shown.csv").open() as f:
        (row,) = list(csv.DictReader(f))
    assert row["consumer"] == "twin_state" and row["source"] == "derived"
    assert int(row["t_ns"]) == state.t_ns and row["seq"] == "41"
    assert float(row["s_little"]) == 45.0 and float(row["r_palm_y"]) == 80.0
    with (tmp_path / "arm_commands.csv").open() as f:
        (row,) = list(csv.DictReader(f))
    assert row["input_seq"] == "41" and row["glove"] == "glove1" and row["source"] == "glove"
    assert float(row["j_gripper"]) == 4.0 and row["aim_base"] == "" and row["t_reach_ns"] == ""

    # an arm commander on a host whose clock is not known yet: not recorded, counted
    p = probe(host_of={"arm_commander": "edge"}, peers=["edge"])
    before = count("arm_command", "clock_unknown")
    await p.on_arm_command(cmd, {})
    assert count("arm_command", "clock_unknown") == before + 1
