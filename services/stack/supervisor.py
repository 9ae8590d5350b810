"""Runs the stack's processes: logs to files, reports and restarts a process that dies,
stops everything in reverse order on request (SIGTERM, then SIGKILL after a grace period)."""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import os
import signal
import sys
from collections.abc import Callable, Collection
from dataclasses import dataclass, field
from pathlib import Path

from services.stack.plan import Proc

Say = Callable[[str], None]


@dataclass
class Child:
    spec: Proc
    log: Path
    proc: asyncio.subprocess.Process | None = None
    restarts: int = 0
    exits: list[int] = field(default_factory=list)
    log_offset: int = 0  # where this run's output starts in the log
    given_up: bool = False


class Supervisor:
    def __init__(
        self,
        procs: list[Proc],
        log_dir: Path,
        say: Say,
        *,
        max_restarts: int = 3,
        grace_s: float = 10.0,
        cwd: Path | None = None,
    ) -> None:
        self.children = [Child(p, log_dir / f"{p.name}.log") for p in procs]
        self.say = say
        self.max_restarts = max_restarts
        self.grace_s = grace_s
        self.cwd = cwd
        self.stopping = False
        log_dir.mkdir(parents=True, exist_ok=True)
        self._watchers: list[asyncio.Task[None]] = []

    async def start(self, only: Collection[str] | None = None) -> None:
        """Start every child not yet started (or only those named), in the plan's order."""
        for child in self.children:
            if child.proc is not None or (only is not None and child.spec.name not in only):
                continue
            await self._spawn(child)
            self._watchers.append(asyncio.create_task(self._watch(child), name=child.spec.name))

    async def _spawn(self, child: Child) -> None:
        child.log_offset = child.log.stat().st_size if child.log.exists() else 0
        with child.log.open("ab") as log:
            child.proc = await asyncio.create_subprocess_exec(
                *child.spec.argv,
                env={**os.environ, **child.spec.env},
                cwd=self.cwd,
                stdout=log,
                stderr=asyncio.subprocess.STDOUT,
                stdin=asyncio.subprocess.DEVNULL,
                start_new_session=True,  # Ctrl-C reaches us; we stop the children in order
                preexec_fn=_die_with_parent,
            )

    async def _watch(self, child: Child) -> None:
        while True:
            assert child.proc is not None
            code = await child.proc.wait()
            if self.stopping:
                return
            child.exits.append(code)
            tail = _tail(child.log, 8, child.log_offset)
            self.say(f"✗ {child.spec.name} exited with status {code} (log: {child.log})\n{tail}")
            if child.restarts >= self.max_restarts:
                self.say(f"✗ {child.spec.name}: gave up after {child.restarts} restarts")
                child.given_up = True
                return
            child.restarts += 1
            await asyncio.sleep(min(30.0, 2.0**child.restarts))
            if self.stopping:
                return
            self.say(f"↻ restarting {child.spec.name} ({child.restarts}/{self.max_restarts})")
            await self._spawn(child)

    def given_up(self) -> list[str]:
        return [c.spec.name for c in self.children if c.given_up]

    def running(self) -> list[str]:
        return [c.spec.name for c in self.children if c.proc and c.proc.returncode is None]

    def dead(self) -> list[str]:
        return [c.spec.name for c in self.children if c.proc and c.proc.returncode is not None]

    async def stop(self, *, one_by_one: bool = False) -> None:
        """Stop in reverse order: all signalled at once, or (`one_by_one`) each only after
        the one started after it has exited, so nothing downstream is cut off mid-flight."""
        self.stopping = True
        if not one_by_one:
            for child in reversed(self.children):
                if child.proc and child.proc.returncode is None:
                    _signal_group(child.proc, signal.SIGTERM)
        for child in reversed(self.children):
            if child.proc and child.proc.returncode is None:
                if one_by_one:
                    _signal_group(child.proc, signal.SIGTERM)
                try:
                    await asyncio.wait_for(child.proc.wait(), self.grace_s)
                except TimeoutError:
                    self.say(f"! {child.spec.name} ignored SIGTERM for {self.grace_s} s: killed")
                    _signal_group(child.proc, signal.SIGKILL)
                    await child.proc.wait()
        for w in self._watchers:
            w.cancel()
        await asyncio.gather(*self._watchers, return_exceptions=True)


def _die_with_parent() -> None:
    """In the child, before exec: get SIGTERM if the supervisor dies, even by SIGKILL, so a
    killed `greentwin up` leaves no orphans (Linux prctl PR_SET_PDEATHSIG; elsewhere a no-op)."""
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM, 0, 0, 0)  # 1 = PR_SET_PDEATHSIG


def _signal_group(proc: asyncio.subprocess.Process, sig: signal.Signals) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, sig)


def _tail(path: Path, n: int, offset: int = 0) -> str:
    try:
        with path.open("rb") as f:
            f.seek(offset)
            lines = f.read().decode(errors="replace").splitlines()[-n:]
    except OSError:
        return ""
    return "\n".join(f"    {line}" for line in lines)
