"""glove_ingest's body: one source (serial, replay or synthetic) feeding the bus."""

from __future__ import annotations

import asyncio
import contextlib
import functools
import logging
from pathlib import Path

from services.glove_ingest.calibration import CalibrationProfile, load_profile
from services.glove_ingest.channel import GloveChannel
from services.glove_ingest.frames import FrameParser
from services.glove_ingest.replay import sample_of, sleep_until, steps
from services.glove_ingest.samples import SampleBuilder, Source
from services.glove_ingest.serial_link import read_serial
from services.glove_ingest.settings import GloveSettings
from services.glove_ingest.synthetic import synthetic_frame
from shared.errors import GreentwinError
from shared.logs import event
from shared.mqtt import Bus
from shared.recordings import RecordingError, SignFilter, Take, load_recordings
from shared.schemas import GloveOnline, now_ns
from shared.topics import GLOVE_ONLINE

log = logging.getLogger("greentwin.glove_ingest")
# Publishes in flight at once when one task serves many gloves: enough for the client to
# write several per loop iteration, and no more than aiomqtt's warning threshold (10).
CONCURRENT_PUBLISHES = 10


class ConfigError(GreentwinError, ValueError):
    """The settings cannot work (missing recording, broken profile)."""


def glove_ids(settings: GloveSettings) -> list[str]:
    if settings.gloves == 1:
        return [settings.glove]
    return [f"{settings.glove}-{i:03d}" for i in range(settings.gloves)]


def profile_of(settings: GloveSettings) -> CalibrationProfile | None:
    if settings.user is None:
        return None
    try:
        return load_profile(settings.calibration_dir, settings.user)
    except (OSError, ValueError) as exc:
        raise ConfigError(
            f"calibration profile of {settings.user!r} in {settings.calibration_dir}: {exc}"
            " (run `greentwin glove calibrate`)"
        ) from None


def builder_for(settings: GloveSettings, glove: str, source: Source) -> SampleBuilder:
    # A replay carries angles already: the user names whose they are, no profile is applied.
    profile = None if source == "replay" else profile_of(settings)
    return SampleBuilder(glove, source, profile, settings.clock_window)


@functools.cache
def _takes(path: Path, signs: SignFilter = "all") -> list[Take]:
    return load_recordings([path], signs)


def takes_of(settings: GloveSettings) -> list[Take]:
    """The recording to replay, read once (`check` and `run` share it)."""
    if settings.replay_path is None:
        raise ConfigError("source=replay needs --replay_path (GREENTWIN_GLOVE_REPLAY_PATH)")
    if not settings.replay_path.exists():
        raise ConfigError(f"replay path {settings.replay_path} does not exist")
    try:
        takes = _takes(settings.replay_path.resolve(), settings.replay_signs)
    except (OSError, RecordingError) as exc:
        raise ConfigError(f"cannot replay {settings.replay_path}: {exc}") from None
    if not takes:
        which = "" if settings.replay_signs == "all" else f" ({settings.replay_signs} signs)"
        raise ConfigError(f"no takes{which} under {settings.replay_path}")
    return takes


def check(settings: GloveSettings) -> None:
    """Fail fast, before connecting, on settings that cannot work."""
    profile_of(settings)
    if settings.source == "replay":
        takes_of(settings)


def announce(bus: Bus, gloves: list[str]) -> None:
    """Retained `glove/{g}/online` for every glove served, after every connect: predictor
    shards learn the ids they own from it (shared/partition.py)."""

    async def online() -> None:
        for g in gloves:
            msg = GloveOnline(glove=g, state="online", t_ns=now_ns())
            await bus.publish(GLOVE_ONLINE, msg, glove=g)

    bus.on_connect(online)


async def say_gloves_offline(bus: Bus, gloves: list[str]) -> None:
    """On a clean stop: the shards drop these gloves at once."""
    for g in gloves:
        msg = GloveOnline(glove=g, state="offline", t_ns=now_ns())
        await asyncio.wait_for(bus.publish(GLOVE_ONLINE, msg, glove=g), 1.0)


async def run(bus: Bus, settings: GloveSettings) -> None:
    event(log, logging.INFO, "glove_ingest_start", source=settings.source, gloves=settings.gloves)
    gloves = glove_ids(settings)
    announce(bus, gloves)
    try:
        await _serve(bus, settings)
    finally:
        with contextlib.suppress(Exception, asyncio.CancelledError):
            await asyncio.shield(say_gloves_offline(bus, gloves))


async def _serve(bus: Bus, settings: GloveSettings) -> None:
    async with asyncio.TaskGroup() as tg:
        if settings.source == "serial":
            tg.create_task(run_serial(bus, settings), name="glove_ingest.serial")
        elif settings.source == "replay":
            takes = takes_of(settings)
            tg.create_task(
                run_replay(bus, settings, glove_ids(settings), takes), name="glove_ingest.replay"
            )
        else:
            tg.create_task(
                run_synthetic(bus, settings, glove_ids(settings)), name="glove_ingest.synthetic"
            )


async def run_serial(bus: Bus, settings: GloveSettings) -> None:
    channel = GloveChannel(bus, builder_for(settings, settings.glove, "serial"))
    parser = FrameParser()

    async def on_chunk(data: bytes, rx_ns: int) -> None:
        before = parser.garbage_bytes
        items = parser.feed(data)
        channel.garbage(parser.garbage_bytes - before)
        await channel.frames(items, rx_ns)

    await read_serial(
        settings.port,
        settings.baud,
        settings.glove,
        on_chunk,
        parser.reset,
        backoff_base_s=settings.reopen_base_s,
        backoff_cap_s=settings.reopen_cap_s,
    )


async def run_replay(
    bus: Bus, settings: GloveSettings, gloves: list[str], takes: list[Take]
) -> None:
    """Publish the takes' rows on schedule; `t_sense_ns` is when a row is due, on this host.

    One task serves every glove, publishing ten at a time at each due time: a hundred tasks
    awaiting the same client at once cost far more (aiomqtt logs a warning per publish).
    Glove i replays the same rows shifted by i·len/gloves, so the gloves do not move alike.
    """
    channels = [GloveChannel(bus, builder_for(settings, g, "replay")) for g in gloves]
    loop = asyncio.get_running_loop()
    period_ms = 1000.0 / settings.rate_hz
    rows = [step.angles for step in steps(takes, loop=False, period_ms=period_ms)]
    shift = len(rows) // len(channels)
    mono0 = loop.time()
    wall0 = now_ns()
    n = 0
    for n, step in enumerate(steps(takes, loop=settings.loop, period_ms=period_ms)):
        seq = step.seq
        due_s = step.due_ms / 1000.0 / settings.speed
        await sleep_until(loop, mono0 + due_s)
        t_sense_ns = wall0 + round(due_s * 1e9)
        for lo in range(0, len(channels), CONCURRENT_PUBLISHES):
            batch = []
            for i in range(lo, min(lo + CONCURRENT_PUBLISHES, len(channels))):
                ch = channels[i]
                angles = rows[(n + i * shift) % len(rows)] if i else step.angles
                rx_ns = now_ns()
                s = sample_of(ch.glove, seq, t_sense_ns, angles, rx_ns, user=settings.user)
                batch.append(ch.publish(s, rx_ns))
            await asyncio.gather(*batch)
    event(log, logging.INFO, "replay_finished", gloves=len(gloves), samples=n + 1)


async def run_synthetic(bus: Bus, settings: GloveSettings, gloves: list[str]) -> None:
    """Synthetic gloves: their frames go through the same builder as a real glove's."""
    channels = [GloveChannel(bus, builder_for(settings, g, "synthetic")) for g in gloves]
    loop = asyncio.get_running_loop()
    period_s = 1.0 / settings.rate_hz
    mono0 = loop.time()
    seq = 0
    while True:
        await sleep_until(loop, mono0 + seq * period_s)
        for lo in range(0, len(channels), CONCURRENT_PUBLISHES):
            batch = []
            for i in range(lo, min(lo + CONCURRENT_PUBLISHES, len(channels))):
                frame = synthetic_frame(seq, round(seq * period_s * 1e6), phase=i * 0.7)
                batch.append(channels[i].frames([frame], now_ns()))
            await asyncio.gather(*batch)
        seq += 1
