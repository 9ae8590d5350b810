"""Replay of a real recording and the synthetic hand, through a real Mosquitto."""

from __future__ import annotations

import asyncio
import contextlib
import statistics
import subprocess
import sys
from collections.abc import AsyncIterator
from pathlib import Path

import numpy as np
import pytest

from services.glove_ingest.replay import as_glove, steps, take_start_seqs
from services.glove_ingest.service import run
from services.glove_ingest.settings import GloveSettings
from shared.recordings import load_recordings, read_take
from shared.topics import GLOVE_SAMPLE
from tests.conftest import BusFactory
from tests.glove.helpers import Inbox
from tests.glove.vectors import ROOT

pytestmark = pytest.mark.integration
TAKE = ROOT / "tests" / "fixtures" / "asl_small" / "001" / "hello_seg00.csv"


@contextlib.asynccontextmanager
async def running(make_bus: BusFactory, s: GloveSettings) -> AsyncIterator[Inbox]:
    inbox = Inbox()
    await make_bus(
        "watcher", user="predictor", setup=lambda b: b.subscribe(GLOVE_SAMPLE, inbox, observe=True)
    )
    bus = await make_bus(f"glove_ingest-{s.glove}", user="glove_ingest")
    task = asyncio.create_task(run(bus, s), name="glove_ingest-under-test")
    try:
        yield inbox
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


async def test_replay_at_real_speed_is_50_hz_with_the_recorded_angles(
    make_bus: BusFactory, site: str
) -> None:
    s = GloveSettings(source="replay", replay_path=TAKE, glove=f"r{site}", loop=True)
    async with running(make_bus, s) as inbox:
        await inbox.wait(100, timeout=15)
    take = read_take(TAKE)
    items, arrived = inbox.items[:100], inbox.arrived_ns[:100]
    n = len(take)
    # a take is a recording of its own: the loop leaves one seq (and one period) out
    assert [x.seq for x in items] == [*range(n), *range(n + 1, 101)]
    assert all(x.source == "replay" and x.fi is None for x in items)
    for x in items[:n]:
        want = take.angles[x.seq].copy()
        want[5:] = 180.0 - np.mod(180.0 - want[5:], 360.0)  # the tilts as atan2 gives them
        assert x.hand.as_array() == pytest.approx(want, abs=1e-9)
    assert items[n].hand.as_array() == pytest.approx(take.angles[0])
    sense = np.diff([x.t_sense_ns for x in items]) / 1e6
    assert np.allclose(np.delete(sense, n - 1), 20.0, atol=0.01)
    assert sense[n - 1] == pytest.approx(40.0, abs=0.01)
    gaps = np.diff(arrived) / 1e6
    rate = (len(items) - 1) / ((arrived[-1] - arrived[0]) / 1e9)
    jitter = [abs(g - 20.0) for g in gaps]
    print(
        f"replay: {rate:.2f} Hz, jitter p50 {statistics.median(jitter):.2f} ms, "
        f"p99 {np.percentile(jitter, 99):.2f} ms"
    )
    # The sense stamps above are exact; arrival times depend on the machine's load (a
    # shared CI machine at load 15 showed 43 Hz), so only a gross error fails here. The
    # precise rate and jitter are benchmarks/glove_ingest_latency.py's job.
    assert 35.0 <= rate <= 65.0, rate
    assert statistics.median(jitter) < 15.0


async def test_replay_with_a_user_names_whose_hand_it_is(make_bus: BusFactory, site: str) -> None:
    # No calibration profile is needed: a replay carries angles; the user picks the model.
    s = GloveSettings(source="replay", replay_path=TAKE, glove=f"u{site}", user="p001")
    async with running(make_bus, s) as inbox:
        await inbox.wait(5)
    assert {x.user for x in inbox.items} == {"p001"}


async def test_replay_faster_and_many_gloves(make_bus: BusFactory, site: str) -> None:
    s = GloveSettings(
        source="replay", replay_path=TAKE.parent, glove=f"m{site}", speed=4.0, gloves=3
    )
    async with running(make_bus, s) as inbox:
        await inbox.wait(300, timeout=15)
        t0 = asyncio.get_running_loop().time()
        n0 = len(inbox.items)
        await asyncio.sleep(1.0)
        rate = (len(inbox.items) - n0) / (asyncio.get_running_loop().time() - t0)
    gloves = {x.glove for x in inbox.items}
    assert gloves == {f"m{site}-000", f"m{site}-001", f"m{site}-002"}
    assert 3 * 200 * 0.6 <= rate <= 3 * 200 * 1.2, rate  # 4x speed: 200 Hz per glove
    firsts, cycle = take_start_seqs([len(t) for t in load_recordings([TAKE.parent])])
    ends = (*firsts[1:], cycle)
    every = [c * cycle + f + i for c in range(4) for f, e in zip(firsts, ends, strict=True)
             for i in range(e - f - 1)]  # fmt: skip
    for g in gloves:
        seqs = [x.seq for x in inbox.items if x.glove == g]
        assert seqs == every[: len(seqs)]  # in order, one seq left out between takes


async def test_synthetic_hand_is_labelled_and_goes_through_the_frame_path(
    make_bus: BusFactory, site: str
) -> None:
    s = GloveSettings(source="synthetic", glove=f"s{site}")
    async with running(make_bus, s) as inbox:
        await inbox.wait(20)
    assert all(x.source == "synthetic" and x.fi is not None for x in inbox.items)
    assert len({x.hand.thumb for x in inbox.items}) > 5  # it moves


def test_bad_settings_exit_2_with_a_clear_message(tmp_path: Path) -> None:
    bad_csv = tmp_path / "broken.csv"
    bad_csv.write_text("time,a,b\n1,2,3\n")
    (tmp_path / "empty").mkdir()
    for args, needle in (
        (["--source", "replay", "--replay_path", str(tmp_path / "nope")], "does not exist"),
        (["--source", "replay"], "needs --replay_path"),
        (["--user", "zed", "--calibration_dir", str(tmp_path)], "glove calibrate"),
        (["--source", "bluetooth"], "source"),
        (["--source", "replay", "--replay_path", str(bad_csv)], "header must be"),
        (["--source", "replay", "--replay_path", str(tmp_path / "empty")], "no takes"),
    ):
        proc = subprocess.run(
            [sys.executable, "-m", "services.glove_ingest", *args],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert proc.returncode == 2, (args, proc.stderr)
        assert needle in proc.stderr, (args, proc.stderr)


def test_replayed_rows_are_what_a_glove_sends_and_takes_are_never_joined() -> None:
    """A spin stored unwrapped (the data set keeps roll continuous within a take) comes out
    wrapped as atan2 gives it, not clipped at ±180° (which would hold the hand there); a new
    take leaves one seq and one period out."""
    row = np.array([50.0, -3.0, 10.0, 20.0, 30.0, -413.0, 190.0])
    assert as_glove(row) == pytest.approx([45.0, 0.0, 10.0, 20.0, 30.0, -53.0, -170.0])
    assert as_glove(np.array([0, 0, 0, 0, 0, 180.0, -180.0]))[5:] == pytest.approx([180, 180])
    take = read_take(TAKE)
    got = list(steps([take, take], loop=False))
    n = len(take)
    assert [s.seq for s in got] == [*range(n), *range(n + 1, 2 * n + 1)]
    assert got[n].due_ms - got[n - 1].due_ms == pytest.approx(40.0)
    assert take_start_seqs([n, n, 3]) == ([0, n + 1, 2 * n + 2], 2 * n + 6)
