"""What one process of each service holds, predictor shards, and the 100-glove pipeline, on
this machine, with the real services as processes and a private Mosquitto (issue 15).

    .venv/bin/python benchmarks/throughput.py services [--seconds 10]
    .venv/bin/python benchmarks/throughput.py shards --gloves 40 --shards 1,2,4
    .venv/bin/python benchmarks/throughput.py pipeline --gloves 100 --ingest 2 --shards 2

The load comes from benchmarks/loadgen.py (raw-socket MQTT, pre-encoded payloads) and is
measured by its raw-socket subscriber, each a process of its own with its CPU reported, so
that the service under test runs out of cores first. Ages are from `t_sense_ns` (stamped when
a sample is sent, or, for glove_ingest's replay, when a row is due) to arrival at the
measuring subscriber. The services' own counters (/metrics) say what their bounded,
latest-wins input dropped: superseded (a newer sample of the glove came first) and stale
(older than the 100 ms age limit).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.loadgen import cpu_s
from services.stack.broker import MosquittoBroker, free_port

ROOT = Path(__file__).resolve().parents[1]
LOADGEN = str(ROOT / "benchmarks" / "loadgen.py")
SITE = "bench"
FIXTURE = ROOT / "tests" / "fixtures" / "asl_small"
PROFILE_DIR: Path | None = None  # --profile: every service under cProfile, profiles here
MQTT_PROTOCOL = "5"  # --mqtt-protocol: the services' (the load generator speaks 3.1.1)
PREFIX = {
    "glove_ingest": "GREENTWIN_GLOVE_",
    "predictor": "GREENTWIN_PREDICTOR_",
    "twin_state": "GREENTWIN_TWIN_",
    "arm_commander": "GREENTWIN_ARM_",
    "latency_probe": "GREENTWIN_PROBE_",
}


@dataclass
class Proc:
    name: str
    popen: subprocess.Popen[bytes]
    metrics_port: int = 0
    cpu0: float = 0.0

    def cpu(self) -> float:
        try:
            return cpu_s(self.popen.pid)
        except (FileNotFoundError, ProcessLookupError):
            return float("nan")


@dataclass
class Stack:
    broker: MosquittoBroker
    tmp: Path
    procs: list[Proc] = field(default_factory=list)

    def start(self, service: str, name: str, **own: str) -> Proc:
        prefix = PREFIX[service]
        port = free_port()
        env = {k: v for k, v in os.environ.items() if not k.startswith("GREENTWIN_")}
        env.update(
            GREENTWIN_MQTT_HOST=self.broker.host,
            GREENTWIN_MQTT_PORT=str(self.broker.port),
            GREENTWIN_MQTT_SITE=SITE,
            GREENTWIN_MQTT_PROTOCOL=MQTT_PROTOCOL,
            **{
                f"{prefix}MQTT_USERNAME": service,
                f"{prefix}MQTT_PASSWORD": self.broker.passwords[service],
                f"{prefix}LOG_LEVEL": "WARNING",
                f"{prefix}METRICS_PORT": str(port),
            },
            **own,
        )
        log = (self.tmp / f"{name}.log").open("ab")
        module = f"services.{service}"
        args = [sys.executable, "-m", module]
        if PROFILE_DIR is not None:
            out = PROFILE_DIR / f"{name}.prof"
            args = [
                sys.executable,
                str(ROOT / "benchmarks" / "profile_service.py"),
                module,
                str(out),
            ]
        if service == "predictor" and "GREENTWIN_PREDICTOR_SHARD" in own:
            args += ["--shard", own["GREENTWIN_PREDICTOR_SHARD"]]
        p = Proc(name, subprocess.Popen(args, cwd=ROOT, env=env, stdout=log, stderr=log), port)
        self.procs.append(p)
        return p

    def stop(self) -> None:
        for p in self.procs:
            if p.popen.poll() is None:
                p.popen.send_signal(signal.SIGTERM)
        for p in self.procs:
            try:
                p.popen.wait(15)
            except subprocess.TimeoutExpired:
                p.popen.kill()


@contextlib.contextmanager
def stack() -> Iterator[Stack]:
    with tempfile.TemporaryDirectory(prefix="throughput") as d:
        tmp = Path(d)
        broker = MosquittoBroker(tmp / "mosquitto")
        broker.start()
        s = Stack(broker, tmp)
        try:
            yield s
        finally:
            s.stop()
            broker.stop()


def scrape(port: int) -> str:
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=5) as r:
            return str(r.read().decode())
    except OSError:
        return ""


def counter(text: str, name: str, **labels: str) -> float:
    """The sum of a counter's samples whose labels include `labels`."""
    total = 0.0
    for line in text.splitlines():
        if not line.startswith(name + "{") and not line.startswith(name + " "):
            continue
        if all(f'{k}="{v}"' in line for k, v in labels.items()):
            total += float(line.rsplit(" ", 1)[1])
    return total


async def wait_metrics(procs: list[Proc], timeout: float = 60.0) -> None:
    """Until every process serves /metrics and says it is connected to the broker."""
    end = time.monotonic() + timeout
    for p in procs:
        while time.monotonic() < end:
            if p.popen.poll() is not None:
                raise RuntimeError(f"{p.name} exited with {p.popen.returncode}")
            if "greentwin_mqtt_connected" in (text := scrape(p.metrics_port)) and re.search(
                r"greentwin_mqtt_connected\{[^}]*\} 1\.0", text
            ):
                break
            await asyncio.sleep(0.3)
        else:
            raise TimeoutError(f"{p.name} never connected")


async def loadgen(broker: MosquittoBroker, *args: str) -> dict[str, Any]:
    cmd = [sys.executable, LOADGEN, "publish", broker.host, str(broker.port), "glove_ingest"]
    cmd += [SITE, *args]
    env = {
        **os.environ,
        "LOADGEN_PASSWORD": broker.passwords["glove_ingest"],
        "LOADGEN_PREDICTOR_PASSWORD": broker.passwords["predictor"],
    }
    proc = await asyncio.create_subprocess_exec(
        *cmd, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE, cwd=ROOT, env=env
    )
    out, err = await proc.communicate()
    if proc.returncode:
        raise RuntimeError(f"loadgen failed: {err.decode()[-2000:]}")
    return dict(json.loads(out.decode().strip().splitlines()[-1]))


class Measure:
    def __init__(self, broker: MosquittoBroker, filters: list[str], seconds: float, warmup: float):
        self.args = [sys.executable, LOADGEN, "measure", broker.host, str(broker.port)]
        self.args += ["greentwin_admin", *filters]
        self.env = {**os.environ, "LOADGEN_PASSWORD": broker.passwords["greentwin_admin"]}
        self.args += ["--seconds", str(seconds), "--warmup", str(warmup)]
        self.proc: asyncio.subprocess.Process | None = None

    async def __aenter__(self) -> Measure:
        self.proc = await asyncio.create_subprocess_exec(
            *self.args, stdout=asyncio.subprocess.PIPE, cwd=ROOT, env=self.env
        )
        assert self.proc.stdout is not None
        await self.proc.stdout.readline()  # ready
        return self

    async def result(self) -> dict[str, Any]:
        assert self.proc is not None and self.proc.stdout is not None
        out = await self.proc.stdout.read()
        await self.proc.wait()
        return dict(json.loads(out.decode().strip().splitlines()[-1]))

    async def __aexit__(self, *exc: object) -> None:
        if self.proc is not None and self.proc.returncode is None:
            self.proc.kill()
            await self.proc.wait()


def topic(kind: str) -> str:
    return {
        "sample": f"greentwin/{SITE}/glove/+/sample",
        "predicted": f"greentwin/{SITE}/glove/+/predicted",
        "state": f"greentwin/{SITE}/twin/state",
        "command": f"greentwin/{SITE}/arm/+/command",
    }[kind]


@dataclass
class Run:
    """One measured window: CPU of every process, what was sent and what arrived."""

    cpu: dict[str, float] = field(default_factory=dict)
    gen: dict[str, Any] = field(default_factory=dict)
    got: dict[str, Any] = field(default_factory=dict)
    metrics: dict[str, str] = field(default_factory=dict)
    metrics0: dict[str, str] = field(default_factory=dict)  # at the window's start
    load: tuple[float, float] = (0.0, 0.0)
    seconds: float = 0.0

    def delta(self, name: str, metric: str, **labels: str) -> float:
        """How much a counter of process `name` grew over the measured window."""
        return counter(self.metrics.get(name, ""), metric, **labels) - counter(
            self.metrics0.get(name, ""), metric, **labels
        )

    def cpu_us(self, name: str, per_second: float) -> str:
        """CPU µs that process spent per message (of `per_second`)."""
        if not per_second:
            return "—"
        return f"{self.cpu.get(name, float('nan')) * 1e4 / per_second:.0f}"


async def measured(
    s: Stack,
    kinds: list[str],
    seconds: float,
    gen_args: list[str] | None,
    *,
    warmup: float = 2.0,
) -> Run:
    """Run the load generator (if any) for `warmup + seconds` while measuring `kinds` for the
    last `seconds`; CPU is taken over the measured window."""
    run = Run(load=(os.getloadavg()[0], 0.0))
    broker_pid = s.broker.proc.pid if s.broker.proc else None
    # Without kinds, nothing is measured (a filter nobody publishes keeps the code one path).
    filters = [topic(k) for k in kinds] or [f"greentwin/{SITE}/nothing"]
    async with Measure(s.broker, filters, warmup + seconds, warmup) as m:
        gen = (
            asyncio.create_task(loadgen(s.broker, *gen_args, "--seconds", str(warmup + seconds)))
            if gen_args is not None
            else None
        )
        await asyncio.sleep(warmup)
        run.metrics0 = {p.name: scrape(p.metrics_port) for p in s.procs}
        c0 = {p.name: p.cpu() for p in s.procs}
        b0 = cpu_s(broker_pid) if broker_pid else float("nan")
        t0 = time.monotonic()
        await asyncio.sleep(seconds)
        dt = time.monotonic() - t0
        run.cpu = {p.name: 100 * (p.cpu() - c0[p.name]) / dt for p in s.procs}
        run.cpu["mosquitto"] = 100 * ((cpu_s(broker_pid) if broker_pid else 0.0) - b0) / dt
        run.metrics = {p.name: scrape(p.metrics_port) for p in s.procs}
        run.seconds = dt
        if gen is not None:
            run.gen = await gen
        run.got = await m.result()
    run.load = (run.load[0], os.getloadavg()[0])
    return run


def age(got: dict[str, Any], kind: str) -> tuple[float, float, float]:
    """Arrivals per second over the measured window, and the age's p50 and p99 (ms)."""
    x = got.get(kind) or {}
    rate = int(x.get("n", 0)) / max(float(got.get("window_s", 1.0)), 1e-9)
    return rate, float(x.get("p50_ms", float("nan"))), float(x.get("p99_ms", float("nan")))


def hist_pct(text: str, name: str, q: float, **labels: str) -> float:
    """A percentile (ms) of a Prometheus histogram: the upper bound of its bucket."""
    buckets: list[tuple[float, float]] = []
    for line in text.splitlines():
        if line.startswith(name + "_bucket{") and all(
            f'{k}="{v}"' in line for k, v in labels.items()
        ):
            le = re.search(r'le="([^"]+)"', line)
            if le:
                bound = float("inf") if le.group(1) == "+Inf" else float(le.group(1))
                buckets.append((bound, float(line.rsplit(" ", 1)[1])))
    buckets.sort()
    total = buckets[-1][1] if buckets else 0.0
    for bound, count in buckets:
        if total and count >= q / 100 * total:
            return bound * 1e3
    return float("nan")


def drops(run: Run, name: str) -> tuple[int, int]:
    """Superseded and stale input of process `name` over the measured window."""
    service = name.split("-")[0]
    metric = "greentwin_dropped_messages_total"
    sup = run.delta(name, metric, service=service, reason="superseded")
    stale = run.delta(name, metric, service=service, reason="stale")
    return int(sup), int(stale)


def fmt_cpu(run: Run, names: list[str]) -> str:
    return " + ".join(f"{run.cpu.get(n, float('nan')):.0f}" for n in names)


# -- item 3: one process of each service --------------------------------------------------
async def bench_ingest(gloves: int, seconds: float) -> list[str]:
    with stack() as s:
        p = s.start(
            "glove_ingest",
            "glove_ingest",
            GREENTWIN_GLOVE_SOURCE="replay",
            GREENTWIN_GLOVE_REPLAY_PATH=str(FIXTURE),
            GREENTWIN_GLOVE_GLOVES=str(gloves),
            GREENTWIN_GLOVE_GLOVE="g",
        )
        await wait_metrics([p])
        run = await measured(s, ["sample"], seconds, None)
    rate, p50, p99 = age(run.got, "sample")
    return [
        "glove_ingest",
        f"{gloves} gloves replayed (due at 50 Hz)",
        f"{rate / gloves:.1f} Hz/glove ({rate:,.0f}/s)",
        f"{p50:.1f} / {p99:.1f} (due → received)",
        "—",
        f"{run.cpu['glove_ingest']:.0f}",
        run.cpu_us("glove_ingest", rate) + " (per sample out)",
        f"— + {run.cpu['mosquitto']:.0f} + {run.got.get('cpu_pct', 0):.0f}",
        f"{run.load[0]:.1f}–{run.load[1]:.1f}",
    ]


async def bench_predictor(gloves: int, seconds: float) -> list[str]:
    with stack() as s:
        p = s.start("predictor", "predictor", GREENTWIN_PREDICTOR_HORIZON_MS="20")
        await wait_metrics([p])
        run = await measured(s, ["predicted"], seconds, ["--gloves", str(gloves)])
    rate, p50, p99 = age(run.got, "predicted")
    sup, stale = drops(run, "predictor")
    offered = run.gen.get("hz_per_glove", 0) * gloves
    return [
        "predictor",
        f"{gloves} gloves × 50 Hz ({run.gen.get('hz_per_glove', 0):.1f} sent)",
        f"{rate:,.0f} predictions/s of {gloves * 50:,}",
        f"{p50:.1f} / {p99:.1f} (sample sent → prediction)",
        f"{sup:,} / {stale:,} of {offered * run.seconds:,.0f}",
        *_cpu_columns(run, "predictor", offered),
    ]


def twin_env(tmp: Path, sample_input: str = "always") -> dict[str, str]:
    return {
        "GREENTWIN_TWIN_SAMPLE_INPUT": sample_input,
        "GREENTWIN_TWIN_HTTP_PORT": str(free_port()),
        "GREENTWIN_TWIN_DB_PATH": str(tmp / "twin.sqlite3"),
        "GREENTWIN_TWIN_MAX_GLOVES": "256",
        "GREENTWIN_TWIN_MODE_WAIT_S": "0.2",
        "GREENTWIN_TWIN_TOKENS": '{"bench-viewer-token-0123": "viewer"}',
    }


async def bench_twin(gloves: int, seconds: float, sample_input: str = "always") -> list[str]:
    with stack() as s:
        p = s.start("twin_state", "twin_state", **twin_env(s.tmp, sample_input))
        await wait_metrics([p])
        run = await measured(s, ["state"], seconds, ["--gloves", str(gloves), "--predictions"])
    rate, p50, p99 = age(run.got, "state")
    sup, stale = drops(run, "twin_state")
    # fallback: the twin takes the predictions only (each carries its sample)
    taken = 2 if sample_input == "always" else 1
    offered = run.gen.get("hz_per_glove", 0) * gloves * taken
    inputs = "samples + predictions" if taken == 2 else "predictions carrying their samples"
    return [
        f"twin_state ({sample_input})",
        f"{gloves} gloves × 50 Hz, {inputs}",
        f"{rate:.0f} states/s",
        f"{p50:.1f} / {p99:.1f} (sample sent → first state showing it)",
        f"{sup:,} / {stale:,} of {offered * run.seconds:,.0f}",
        *_cpu_columns(run, "twin_state", offered),
    ]


def _cpu_columns(run: Any, service: str, offered: float) -> list[str]:
    """The table's last columns: the service's CPU %, its µs per input message, the load
    generator's, broker's and measurer's CPU %, and the load average over the run."""
    return [
        f"{run.cpu[service]:.0f}",
        run.cpu_us(service, offered),
        f"{run.gen.get('cpu_pct', 0):.0f} + {run.cpu['mosquitto']:.0f} + "
        f"{run.got.get('cpu_pct', 0):.0f}",
        f"{run.load[0]:.1f}–{run.load[1]:.1f}",
    ]


async def bench_arm(flood: float, seconds: float) -> list[str]:
    with stack() as s:
        p = s.start(
            "arm_commander",
            "arm_commander",
            GREENTWIN_ARM_GLOVE="g000",
            GREENTWIN_ARM_DEFAULT_MODE="Real2Digital",
            GREENTWIN_ARM_STATE_DIR=str(s.tmp / "arm_state"),
        )
        await wait_metrics([p])
        run = await measured(s, ["command"], seconds, ["--gloves", "1", "--flood", str(flood)])
    rate = age(run.got, "command")[0]
    text = run.metrics.get("arm_commander", "")
    rec = run.delta("arm_commander", "greentwin_received_messages_total", topic="glove_sample")
    sup, stale = drops(run, "arm_commander")
    offered = 50 + flood
    name = "greentwin_arm_input_to_frame_seconds"
    return [
        "arm_commander",
        f"its glove at 50 Hz + {flood:,.0f}/s flood on that topic",
        f"{rate:.0f} commands/s; {rec / run.seconds:,.0f} samples/s taken",
        f"≤ {hist_pct(text, name, 50):g} / ≤ {hist_pct(text, name, 99):g} (sample in → frame "
        "out, its histogram)",
        f"{sup:,} / {stale:,} of {offered * run.seconds:,.0f}",
        *_cpu_columns(run, "arm_commander", offered),
    ]


async def bench_probe(gloves: int, seconds: float) -> list[str]:
    with stack() as s:
        p = s.start("latency_probe", "latency_probe")
        await wait_metrics([p])
        run = await measured(s, [], seconds, ["--gloves", str(gloves), "--predictions"])
    rec = run.delta("latency_probe", "greentwin_received_messages_total", service="latency_probe")
    full = run.delta("latency_probe", "greentwin_dropped_messages_total", reason="queue_full")
    offered = run.gen.get("hz_per_glove", 0) * gloves * 2
    return [
        "latency_probe",
        f"{gloves} gloves × 50 Hz, samples + predictions (observes all, FIFO)",
        f"{rec / run.seconds:,.0f}/s of {offered:,.0f}/s observed",
        "—",
        f"{full:,.0f} queue full",
        f"{run.cpu['latency_probe']:.0f}",
        run.cpu_us("latency_probe", offered),
        f"{run.gen.get('cpu_pct', 0):.0f} + {run.cpu['mosquitto']:.0f} + —",
        f"{run.load[0]:.1f}–{run.load[1]:.1f}",
    ]


HEADER = (
    "| service | load | handled | age p50 / p99 ms | superseded / stale (in the window) | "
    "CPU % (it) | CPU µs per input message | CPU % load gen + broker + measure | load avg |"
    "\n|---|---|---|---|---|---|---|---|---|"
)


async def services(args: argparse.Namespace) -> None:
    print(HEADER, flush=True)
    plan: list[tuple[str, float]] = []
    for g in args.ingest_gloves:
        plan.append(("ingest", g))
    for g in args.predictor_gloves:
        plan.append(("predictor", g))
    for g in args.twin_gloves:
        for mode in args.twin_input:
            plan.append((f"twin:{mode}", g))
    for f in args.arm_floods:
        plan.append(("arm", f))
    for g in args.probe_gloves:
        plan.append(("probe", g))
    for what, x in plan:
        what, _, mode = what.partition(":")
        if args.only and what not in args.only:
            continue
        if what == "twin":
            row = await bench_twin(int(x), args.seconds, mode)
        else:
            fn = {
                "ingest": bench_ingest,
                "predictor": bench_predictor,
                "arm": bench_arm,
                "probe": bench_probe,
            }[what]
            row = await fn(int(x) if what != "arm" else x, args.seconds)  # type: ignore[operator]
        print("| " + " | ".join(row) + " |", flush=True)


# -- item 4: predictor shards ----------------------------------------------------------------
async def shards(args: argparse.Namespace) -> None:
    print(
        "| gloves | shards | sent Hz/glove | predictions/s | of | p50 ms | p99 ms | "
        "superseded / stale | CPU % per shard | CPU % load gen + broker + measure | load avg |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for gloves in args.gloves:
        for n in args.shards:
            with stack() as s:
                procs = []
                for i in range(n):
                    own = {"GREENTWIN_PREDICTOR_HORIZON_MS": "20"}
                    if n > 1:
                        own["GREENTWIN_PREDICTOR_SHARD"] = f"{i}/{n}"
                    procs.append(s.start("predictor", f"predictor-{i}of{n}", **own))
                await wait_metrics(procs)
                gen = ["--gloves", str(gloves), "--announce", "--settle", "1.5"]
                run = await measured(s, ["predicted"], args.seconds, gen, warmup=3.5)
            nrec, p50, p99 = age(run.got, "predicted")
            sup = stale = 0
            for p in procs:
                a, b = drops(run, p.name)
                sup, stale = sup + a, stale + b
            per = " / ".join(f"{run.cpu[p.name]:.0f}" for p in procs)
            print(
                f"| {gloves} | {n} | {run.gen.get('hz_per_glove', 0):.1f} | "
                f"{nrec:,.0f} | {gloves * 50:,} | {p50:.1f} | {p99:.1f} | "
                f"{sup:,} / {stale:,} | {per} | {run.gen.get('cpu_pct', 0):.0f} + "
                f"{run.cpu['mosquitto']:.0f} + {run.got.get('cpu_pct', 0):.0f} | "
                f"{run.load[0]:.1f}–{run.load[1]:.1f} |",
                flush=True,
            )


# -- item 5: ingest → predictor → twin --------------------------------------------------------
async def pipeline(args: argparse.Namespace) -> None:
    gloves, k, n = args.gloves, args.ingest, args.shards
    with stack() as s:
        procs = []
        for i in range(n):
            own = {"GREENTWIN_PREDICTOR_HORIZON_MS": "20"}
            if n > 1:
                own["GREENTWIN_PREDICTOR_SHARD"] = f"{i}/{n}"
            procs.append(s.start("predictor", f"predictor-{i}of{n}", **own))
        procs.append(s.start("twin_state", "twin_state", **twin_env(s.tmp, args.twin_input)))
        await wait_metrics(procs)
        for j in range(k):
            share = gloves // k + (1 if j < gloves % k else 0)
            procs.append(
                s.start(
                    "glove_ingest",
                    f"glove_ingest-{j}",
                    GREENTWIN_GLOVE_SOURCE="replay",
                    GREENTWIN_GLOVE_REPLAY_PATH=str(FIXTURE),
                    GREENTWIN_GLOVE_GLOVES=str(share),
                    GREENTWIN_GLOVE_GLOVE=f"i{j}",
                )
            )
        await wait_metrics(procs)
        run = await measured(s, ["sample", "predicted", "state"], args.seconds, None, warmup=5)
    print(
        f"\n## {gloves} gloves × 50 Hz: {k} glove_ingest → {n} predictor → 1 twin_state "
        f"(sample_input={args.twin_input})\n\n"
        "| stage | arrived /s | age p50 ms | age p99 ms |\n|---|---|---|---|"
    )
    for kind, what in (
        ("sample", "sample due → on the broker (measured)"),
        ("predicted", "sample due → prediction"),
        ("state", "sample due → first twin state showing it"),
    ):
        nrec, p50, p99 = age(run.got, kind)
        print(f"| {what} | {nrec:,.0f} | {p50:.1f} | {p99:.1f} |")
    print("\n| process | CPU % | superseded | stale |\n|---|---|---|---|")
    for p in s.procs:
        sup, stale = drops(run, p.name)
        print(f"| {p.name} | {run.cpu[p.name]:.0f} | {sup:,} | {stale:,} |")
    print(
        f"| mosquitto | {run.cpu['mosquitto']:.0f} | | |\n"
        f"| measuring subscriber | {run.got.get('cpu_pct', 0):.0f} | | |\n\n"
        f"load average {run.load[0]:.1f} at the start, {run.load[1]:.1f} at the end"
    )


def ints(text: str) -> list[int]:
    return [int(x) for x in text.split(",") if x]


async def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    sv = sub.add_parser("services", help="one process of each service")
    sv.add_argument("--seconds", type=float, default=10.0)
    sv.add_argument("--ingest-gloves", type=ints, default=[50, 100, 150, 200])
    sv.add_argument("--predictor-gloves", type=ints, default=[20, 30, 40, 50])
    sv.add_argument("--twin-gloves", type=ints, default=[25, 50, 100])
    sv.add_argument(
        "--twin-input",
        type=lambda t: t.split(","),
        default=["always", "fallback"],
        help="the twin's sample_input modes to measure",
    )
    sv.add_argument("--arm-floods", type=ints, default=[0, 1000, 5000])
    sv.add_argument("--probe-gloves", type=ints, default=[50, 100])
    sv.add_argument("--only", type=lambda t: t.split(","), default=None)
    sh = sub.add_parser("shards", help="1, 2, 4 predictor processes")
    sh.add_argument("--gloves", type=ints, default=[40])
    sh.add_argument("--shards", type=ints, default=[1, 2, 4])
    sh.add_argument("--seconds", type=float, default=10.0)
    pl = sub.add_parser("pipeline", help="ingest → predictor → twin")
    pl.add_argument("--gloves", type=int, default=100)
    pl.add_argument("--ingest", type=int, default=2)
    pl.add_argument("--shards", type=int, default=2)
    pl.add_argument("--seconds", type=float, default=15.0)
    pl.add_argument("--twin-input", choices=("always", "fallback"), default="fallback")
    for p in (sv, sh, pl):
        p.add_argument("--profile", type=Path, default=None, help="cProfile each service here")
        p.add_argument("--mqtt-protocol", choices=("5", "3.1.1"), default="5")
    args = ap.parse_args()
    global PROFILE_DIR, MQTT_PROTOCOL
    PROFILE_DIR = args.profile
    MQTT_PROTOCOL = args.mqtt_protocol
    if PROFILE_DIR is not None:
        PROFILE_DIR.mkdir(parents=True, exist_ok=True)
    print(
        f"machine: {os.cpu_count()} cores, Python {sys.version.split()[0]}, load average "
        f"{os.getloadavg()[0]:.1f} at the start (a shared machine: others' work beside it)\n",
        flush=True,
    )
    await {"services": services, "shards": shards, "pipeline": pipeline}[args.cmd](args)
    print(f"\nload average at the end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    asyncio.run(main())
