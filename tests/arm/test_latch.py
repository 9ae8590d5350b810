"""Durable safety state: the e-stop and the mode survive a restart; stale messages lose."""

from __future__ import annotations

from pathlib import Path

from services.arm_commander.commander import Commander
from services.arm_commander.config import DEFAULT
from services.arm_commander.latch_store import Latch, LatchStore
from shared.schemas import EStop, TwinMode, now_ns
from tests.arm.test_commander import Clock, FakeHardware, run_for, sample


def commander(store: LatchStore, mode: str = "Real2Digital") -> tuple[Commander, Clock]:
    clock = Clock()
    c = Commander(
        "arm1",
        DEFAULT,
        FakeHardware(),  # type: ignore[arg-type]
        default_mode=mode,  # type: ignore[arg-type]
        clock=clock,
        store=store,
    )
    return c, clock


def stop(engaged: bool, t_ns: int, reason: str = "test") -> EStop:
    return EStop(arm="arm1", engaged=engaged, by="operator", reason=reason, t_ns=t_ns)


async def test_an_engaged_estop_survives_a_restart_and_is_reasserted(tmp_path: Path) -> None:
    store = LatchStore(tmp_path, "gh1", "arm1")
    c, _ = commander(store)
    t = now_ns()
    assert c.on_estop(stop(True, t, "hand in the tray"))
    c.flush_latch()  # the service does this in a thread right after the halt
    del c  # the process dies; the broker lost the retained e-stop too

    again, clock = commander(store)
    assert again.status()[0] == "estop"
    msg = again.estop_message()
    assert msg is not None and msg.engaged and msg.t_ns == t and msg.reason == "hand in the tray"
    assert again.on_sample(sample(1), now_ns()) is False  # the glove does not drive it
    held = await run_for(again, clock, 0.2)
    assert all(h.source == "watchdog" for h in held)


async def test_a_reset_older_than_the_engagement_is_ignored(tmp_path: Path) -> None:
    c, _ = commander(LatchStore(tmp_path, "gh1", "arm1"))
    t = now_ns()
    c.on_estop(stop(True, t))
    # A broker restarted from an old save re-delivers the reset from before the stop.
    assert c.on_estop(stop(False, t - 1, "old reset")) is False
    assert c.status()[0] == "estop"
    assert c.on_estop(stop(False, t + 1, "checked")) is True
    assert c.status()[0] != "estop"
    # ... and the old engage message, re-delivered after the reset, does not re-latch it.
    assert c.on_estop(stop(True, t)) is False
    assert c.status()[0] != "estop"


async def test_a_mode_older_than_the_one_held_is_ignored_across_restarts(tmp_path: Path) -> None:
    store = LatchStore(tmp_path, "gh1", "arm1")
    c, _ = commander(store, mode="Digital2Digital")
    t = now_ns()
    assert c.on_mode(TwinMode(mode="Digital2Real", version=5, t_ns=t, by="admin"))
    c.flush_latch()
    stale = TwinMode(mode="Real2Digital", version=3, t_ns=t - 2_000_000_000, by="admin")
    assert c.on_mode(stale) is False and c.mode == "Digital2Real"
    restarted, _ = commander(store, mode="Digital2Digital")
    assert restarted.mode == "Digital2Real"  # not the default, not the stale retained one
    assert restarted.on_mode(stale) is False


def test_an_unreadable_latch_file_is_treated_as_engaged(tmp_path: Path) -> None:
    store = LatchStore(tmp_path, "gh1", "arm1")
    store.path.write_text("{not json")
    latch = store.load()
    assert latch.estop and "unreadable" in latch.estop_reason
    store.save(Latch())
    assert store.load() == Latch()


async def test_a_late_sample_does_not_buy_the_arm_time(tmp_path: Path) -> None:
    c, clock = commander(LatchStore(tmp_path, "gh1", "arm1"))
    assert c.on_sample(sample(1), now_ns())
    late = sample(2).model_copy(update={"t_sense_ns": now_ns() - 80_000_000})
    assert c.on_sample(late, now_ns())  # 80 ms old: still within the age limit
    # The watchdog counts from when it was sensed: 80 ms already gone, 20 ms left of 100.
    assert c.sup.last_input_s is not None
    assert abs((clock.t - c.sup.last_input_s) - 0.0) < 1e-3  # the first one was newer
    c2, clock2 = commander(LatchStore(tmp_path, "gh2", "arm1"))
    assert c2.on_sample(late.model_copy(update={"t_sense_ns": now_ns() - 80_000_000}), now_ns())
    assert c2.sup.last_input_s is not None
    assert 0.075 < clock2.t - c2.sup.last_input_s < 0.1
    too_old = sample(3).model_copy(update={"t_sense_ns": now_ns() - 150_000_000})
    assert c2.on_sample(too_old, now_ns()) is False  # never acted on
