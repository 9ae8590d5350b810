"""How loaded the machine was while the experiment ran, and whether its own processes were
starved of CPU (issue 17): then the stage delays measure the machine, not the network.

Measured (`Monitor`): the load average at the start, every progress tick and at the end; the
lag of the experiment's own event loop (it runs the emulated link: a late timer there is a
late relayed message); per service process, from `/proc/<pid>/task/*/schedstat`, the time it
ran and the time it was runnable but waited for a CPU (the kernel's run-queue wait), and its
CPU time. Judged (`judge`, pure): starved when any of

- the event loop's p99 timer lag exceeds `LOOP_LAG_P99_MS` (the relay holds messages that much
  past their emulated delay);
- a service waited for a CPU, on average over its time slices, longer than
  `WAIT_PER_SLICE_MS` (each message it handles is that much later);
- the measured network mean exceeds the emulated link's in-order expectation by more than
  max(`NETWORK_EXCESS_MS`, `NETWORK_EXCESS` × it): the link is emulated, so everything past
  it is this machine.

Calibrated on the 2-core VM (edge, 10-12 s runs): at load 1.9 the loop lag p99 was 5.7 ms and
the network mean 24.6 ms against 21.4 expected; with four CPU hogs beside it (load 5.7) 15 ms
and 30.9 ms. The run-queue wait per slice stayed 0.6-1.3 ms in both (the kernel favours
processes that sleep), and the wait share about 50 % in both, so the share is reported but
judges nothing.
"""

from __future__ import annotations

import asyncio
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

LOOP_LAG_P99_MS = 10.0
WAIT_PER_SLICE_MS = 5.0
NETWORK_EXCESS = 0.5
NETWORK_EXCESS_MS = 8.0
THRESHOLDS: dict[str, float] = {
    "loop_lag_p99_ms": LOOP_LAG_P99_MS,
    "wait_per_slice_ms": WAIT_PER_SLICE_MS,
    "network_excess": NETWORK_EXCESS,
    "network_excess_ms": NETWORK_EXCESS_MS,
}


@dataclass(frozen=True)
class ProcTimes:
    """One process, all its threads: on a CPU, runnable but waiting, slices, CPU time."""

    run_ns: int
    wait_ns: int
    slices: int
    cpu_s: float


def proc_times(pid: int, proc: Path = Path("/proc")) -> ProcTimes | None:
    """From /proc (None when the process is gone or the kernel keeps no schedstat)."""
    run = wait = slices = 0
    try:
        for task in (proc / str(pid) / "task").iterdir():
            try:
                a, b, c = (task / "schedstat").read_text().split()[:3]
            except (OSError, ValueError):
                continue
            run, wait, slices = run + int(a), wait + int(b), slices + int(c)
        stat = (proc / str(pid) / "stat").read_text()
    except OSError:
        return None
    fields = stat[stat.rindex(")") + 2 :].split()
    ticks = os.sysconf("SC_CLK_TCK")
    cpu = (int(fields[11]) + int(fields[12])) / ticks  # utime, stime
    return ProcTimes(run, wait, slices, cpu)


def loadavg() -> tuple[float, float, float]:
    try:
        return os.getloadavg()
    except OSError:
        return (float("nan"),) * 3


@dataclass
class LoopLag:
    """How late a short timer fires on this event loop (ms), while it runs."""

    interval_s: float = 0.01
    lags_ms: list[float] = field(default_factory=list)
    limit: int = 200_000

    async def run(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            t = loop.time()
            await asyncio.sleep(self.interval_s)
            if len(self.lags_ms) < self.limit:
                self.lags_ms.append(max(0.0, (loop.time() - t - self.interval_s) * 1e3))

    def stats(self) -> dict[str, float] | None:
        if not self.lags_ms:
            return None
        a = np.asarray(self.lags_ms)
        return {
            "n": float(len(a)),
            "p50_ms": float(np.percentile(a, 50)),
            "p99_ms": float(np.percentile(a, 99)),
            "max_ms": float(a.max()),
        }


@dataclass
class Monitor:
    """Load, loop lag and per-process CPU of one run."""

    lag: LoopLag = field(default_factory=LoopLag)
    load: list[tuple[float, float, float, float]] = field(default_factory=list)  # t, 1/5/15
    pids: dict[str, int] = field(default_factory=dict)
    first: dict[str, ProcTimes] = field(default_factory=dict)
    last: dict[str, ProcTimes] = field(default_factory=dict)
    t_first: float | None = None
    t_last: float | None = None
    _t0: float = field(default_factory=time.monotonic)

    def sample_load(self) -> None:
        self.load.append((time.monotonic() - self._t0, *loadavg()))

    def begin(self, pids: Mapping[str, int]) -> None:
        """At the start of the measured run: the processes to follow, their times so far."""
        self.pids = dict(pids)
        self.first = {n: t for n, p in self.pids.items() if (t := proc_times(p)) is not None}
        self.t_first = time.monotonic()
        self.sample_load()

    def end(self) -> None:
        self.last = {n: t for n, p in self.pids.items() if (t := proc_times(p)) is not None}
        self.t_last = time.monotonic()
        self.sample_load()

    def report(self) -> dict[str, Any]:
        wall = (self.t_last or time.monotonic()) - (self.t_first or self._t0)
        procs: dict[str, dict[str, float]] = {}
        for name, a in self.first.items():
            b = self.last.get(name)
            if b is None:
                continue
            run, wait, slices = b.run_ns - a.run_ns, b.wait_ns - a.wait_ns, b.slices - a.slices
            procs[name] = {
                "cpu_s": round(b.cpu_s - a.cpu_s, 3),
                "cpu_share": round((b.cpu_s - a.cpu_s) / wall, 4) if wall > 0 else 0.0,
                "run_ms": run / 1e6,
                "wait_ms": wait / 1e6,
                "slices": float(slices),
                "wait_per_slice_ms": wait / 1e6 / slices if slices else 0.0,
                "wait_share": wait / (run + wait) if run + wait else 0.0,
            }
        one = [x[1] for x in self.load if np.isfinite(x[1])]
        return {
            "cores": os.cpu_count(),
            "load_start": list(self.load[0][1:]) if self.load else None,
            "load_end": list(self.load[-1][1:]) if self.load else None,
            "load1_max": max(one) if one else None,
            "load1_mean": float(np.mean(one)) if one else None,
            "loop_lag": self.lag.stats(),
            "wall_s": wall,
            "processes": procs,
        }


def judge(
    machine: Mapping[str, Any] | None,
    network_mean_ms: float | None,
    expected_ms: float | None,
) -> dict[str, Any]:
    """Whether the run's own processes were starved, and the evidence (pure)."""
    reasons: list[str] = []
    m = machine or {}
    lag = m.get("loop_lag")
    if lag and lag["p99_ms"] > LOOP_LAG_P99_MS:
        reasons.append(
            f"the experiment's event loop (which relays the emulated link) ran late: timer lag "
            f"p99 {lag['p99_ms']:.1f} ms, max {lag['max_ms']:.0f} ms (limit {LOOP_LAG_P99_MS:g})"
        )
    for name, p in (m.get("processes") or {}).items():
        if p["wait_per_slice_ms"] > WAIT_PER_SLICE_MS:
            reasons.append(
                f"{name} waited for a CPU {p['wait_per_slice_ms']:.1f} ms per time slice "
                f"({100 * p['wait_share']:.0f} % of the time it wanted to run; limit "
                f"{WAIT_PER_SLICE_MS:g} ms)"
            )
    if network_mean_ms is not None and expected_ms is not None:
        limit = expected_ms + max(NETWORK_EXCESS_MS, NETWORK_EXCESS * expected_ms)
        if network_mean_ms > limit:
            reasons.append(
                f"network one-way mean {network_mean_ms:.1f} ms against the emulated link's "
                f"{expected_ms:.1f} ms (limit {limit:.1f}): past the relay everything runs on "
                "this machine"
            )
    load = m.get("load1_max")
    cores = m.get("cores")
    return {
        "starved": bool(reasons),
        "reasons": reasons,
        "load": {k: m.get(k) for k in ("cores", "load_start", "load_end", "load1_max")},
        "load1_max_per_core": load / cores if load is not None and cores else None,
        "thresholds": THRESHOLDS,
    }


def warning(verdict: Mapping[str, Any]) -> str | None:
    """One line for the terminal and the report, or None when not starved."""
    if not verdict.get("starved"):
        return None
    ld = verdict["load"]
    start = ld.get("load_start") or [float("nan")]
    end = ld.get("load_end") or [float("nan")]
    return (
        "WARNING: the machine, not the network, shaped these numbers — the experiment's own "
        f"processes were starved of CPU (load average {start[0]:.2f} at the start, "
        f"{end[0]:.2f} at the end, max {ld.get('load1_max') or float('nan'):.2f} on "
        f"{ld.get('cores')} cores): " + "; ".join(verdict["reasons"])
    )
