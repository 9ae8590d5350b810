"""The edge/cloud latency experiment: the whole pipeline on one machine, the glove's link
emulated, the probe recording everything, then the report.

Layout: a private Mosquitto; the emulator in front of it for the *edge host* (glove_ingest and
an edge probe instance that answers clock pings); the server side (predictor, twin_state and
the recording probe) connects to the broker directly, as Node-RED and the broker share the
server in the paper. Every service is a real `python -m services.<name>` subprocess.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import importlib.util
import json
import os
import re
import secrets
import signal
import sys
import time
import urllib.request
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from services.latency_probe.emulator import Relay
from services.latency_probe.netmodel import Scenario, in_order_mean_ms, parse_model
from services.twin_state.browser import HEADLESS_ARGS, chromium_binary
from shared.broker import REPO_ROOT, MosquittoBroker, free_port


def default_recording() -> Path:
    """The full data set beside the checkout when present, else the test fixture's takes."""
    full = REPO_ROOT.parent / "shared" / "data" / "asl_dataglove" / "001"
    return full if full.is_dir() else REPO_ROOT / "tests" / "fixtures" / "asl_small" / "001"


@dataclass
class ExperimentConfig:
    scenario: Scenario
    duration_s: float
    out: Path
    recording: Path = field(default_factory=default_recording)
    speed: float = 1.0
    delay_model: str | None = None  # default: the scenario's preset
    seed: int = 0
    python: str = sys.executable
    glove: str = "glove1"
    predictor_model: Path | None = None  # default: the predictor's own default model
    browser: bool = False  # open the twin's 3D page in headless chromium to measure render


@dataclass
class ServiceRun:
    name: str
    module: str
    status: str = "not started"
    rc: int | None = None
    log: Path | None = None
    proc: asyncio.subprocess.Process | None = None


# name → (module, MQTT user, env prefix, through the emulated link?)
PIPELINE: dict[str, tuple[str, str, str, bool]] = {
    "latency_probe": ("services.latency_probe", "latency_probe", "GREENTWIN_PROBE_", False),
    "latency_probe_edge": ("services.latency_probe", "latency_probe", "GREENTWIN_PROBE_", True),
    "predictor": ("services.predictor", "predictor", "GREENTWIN_PREDICTOR_", False),
    "twin_state": ("services.twin_state", "twin_state", "GREENTWIN_TWIN_", False),
    "glove_ingest": ("services.glove_ingest", "glove_ingest", "GREENTWIN_GLOVE_", True),
}


def available(module: str) -> bool:
    try:
        return importlib.util.find_spec(f"{module}.__main__") is not None
    except ModuleNotFoundError:
        return False


@dataclass(frozen=True)
class Ports:
    relay: int
    probe_metrics: int
    twin_http: int
    twin_token: str


def service_env(
    cfg: ExperimentConfig, name: str, broker: MosquittoBroker, ports: Ports
) -> dict[str, str]:
    _module, user, prefix, remote = PIPELINE[name]
    env = {
        "GREENTWIN_MQTT_HOST": broker.host,
        "GREENTWIN_MQTT_PORT": str(ports.relay if remote else broker.port),
        "GREENTWIN_MQTT_SITE": "exp",
        f"{prefix}MQTT_USERNAME": user,
        f"{prefix}MQTT_PASSWORD": broker.passwords[user],
        f"{prefix}LOG_FORMAT": "json",
        f"{prefix}METRICS_PORT": "0",
        # Samples older than this are never acted on; the cloud preset's link alone is
        # longer than the edge's 100 ms (docs/decisions.md, "age limit").
        "GREENTWIN_MQTT_MAX_AGE_MS": "100" if cfg.scenario == "edge" else "400",
    }
    run = cfg.out / "run"
    own: dict[str, dict[str, str]] = {
        "latency_probe": {
            "GREENTWIN_PROBE_PROBE_ID": "server",
            "GREENTWIN_PROBE_PEERS": '["edge"]',
            "GREENTWIN_PROBE_HOST_OF": '{"glove_ingest": "edge"}',
            "GREENTWIN_PROBE_LINK": cfg.scenario,
            "GREENTWIN_PROBE_PER_GLOVE": "true",
            "GREENTWIN_PROBE_PING_INTERVAL_S": "0.2",
            "GREENTWIN_PROBE_ESTIMATE_INTERVAL_S": "1.0",
            "GREENTWIN_PROBE_RECORD_DIR": str(cfg.out / "raw"),
            "GREENTWIN_PROBE_METRICS_PORT": str(ports.probe_metrics),
        },
        "latency_probe_edge": {
            "GREENTWIN_PROBE_PROBE_ID": "edge",
            "GREENTWIN_PROBE_OBSERVE": "false",
            "GREENTWIN_PROBE_CLIENT_ID": "latency_probe-edge",
        },
        "arm_commander": {"GREENTWIN_ARM_STATE_DIR": str(run / "arm_state")},
        "predictor": {"GREENTWIN_PREDICTOR_LINK": cfg.scenario}
        | ({"GREENTWIN_PREDICTOR_MODEL": str(cfg.predictor_model)} if cfg.predictor_model else {}),
        "twin_state": {
            "GREENTWIN_TWIN_HTTP_PORT": str(ports.twin_http),
            "GREENTWIN_TWIN_LATENCY_LINK": cfg.scenario,
            "GREENTWIN_TWIN_TOKENS": json.dumps({ports.twin_token: "viewer"}),
            "GREENTWIN_TWIN_DB_PATH": str(run / "twin_events.sqlite3"),
        },
        "glove_ingest": {
            "GREENTWIN_GLOVE_SOURCE": "replay",
            "GREENTWIN_GLOVE_REPLAY_PATH": str(cfg.recording),
            "GREENTWIN_GLOVE_GLOVE": cfg.glove,
            "GREENTWIN_GLOVE_SPEED": str(cfg.speed),
            "GREENTWIN_GLOVE_LOOP": "true",
        },
    }
    env.update(own[name])
    return env


def _get(url: str, token: str | None = None) -> str | None:
    req = urllib.request.Request(url)
    if token:
        req.add_header("Authorization", f"Bearer {token}")
    try:
        with urllib.request.urlopen(req, timeout=2) as r:
            return str(r.read().decode())
    except OSError:
        return None


def render_stats(ports: Ports) -> dict[str, float] | None:
    """The 3D page's scene-update times as the twin collected them (its /metrics and REST)."""
    text = _get(f"http://127.0.0.1:{ports.twin_http}/metrics/")  # mounted on the twin's app
    stats = _get(f"http://127.0.0.1:{ports.twin_http}/api/v1/render", ports.twin_token)
    if text is None or stats is None:
        return None
    vals: dict[str, float] = {}
    for key in ("sum", "count"):
        m = re.search(rf"^greentwin_twin_page_scene_update_ms_{key} (\S+)$", text, re.M)
        if m:
            vals[key] = float(m.group(1))
    body = json.loads(stats)
    if not vals.get("count"):
        return None
    return {
        "n": vals["count"],
        "mean": vals["sum"] / vals["count"],
        "p50": float(body.get("scene_p50_ms") or float("nan")),
        "p99": float(body.get("scene_p99_ms") or float("nan")),
        "sd": float("nan"),
        "frame_p50_ms": float(body.get("frame_p50_ms") or float("nan")),
        "webgl": float(bool(body.get("webgl"))),
    }


def _scrape_count(port: int) -> int:
    """Glove samples the probe has measured so far (from its /metrics)."""
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=1) as r:
            text = r.read().decode()
    except OSError:
        return -1
    total = 0.0
    for m in re.finditer(r"^greentwin_one_way_latency_seconds_count\{[^}]*\} (\S+)$", text, re.M):
        total += float(m.group(1))
    return int(total)


Progress = Callable[[float, str], None]


def _last_line(log: Path | None) -> str:
    """The last thing a service said (its refusal to start, usually)."""
    if log is None or not log.exists():
        return ""
    lines = [ln for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
    if not lines:
        return "(no output)"
    last = lines[-1]
    with contextlib.suppress(ValueError, AttributeError):
        last = str(json.loads(last).get("event", last))
    return last[:200]


async def _start(
    cfg: ExperimentConfig, name: str, env: dict[str, str], runs: dict[str, ServiceRun]
) -> None:
    module = PIPELINE[name][0]
    run = runs[name] = ServiceRun(name, module)
    if not available(module):
        run.status = f"missing: {module} has no __main__ in this checkout (not built yet)"
        return
    run.log = cfg.out / "run" / f"{name}.log"
    with run.log.open("wb") as log:
        run.proc = await asyncio.create_subprocess_exec(
            cfg.python,
            "-m",
            module,
            cwd=str(REPO_ROOT),
            env={**os.environ, **env},
            stdout=log,
            stderr=asyncio.subprocess.STDOUT,
        )
    run.status = "running"


async def _stop(run: ServiceRun) -> None:
    proc = run.proc
    if proc is None:
        return
    if proc.returncode is None:
        with contextlib.suppress(ProcessLookupError):
            proc.send_signal(signal.SIGTERM)
        try:
            await asyncio.wait_for(proc.wait(), 10)
        except TimeoutError:
            proc.kill()
            await proc.wait()
        if run.status == "running":
            run.status = "ran"
    run.rc = proc.returncode


async def _open_page(
    cfg: ExperimentConfig, ports: Ports, runs: dict[str, ServiceRun]
) -> tuple[asyncio.subprocess.Process | None, str]:
    """Headless chromium on the twin's page (software WebGL), reporting its render times."""
    twin = runs.get("twin_state")
    if twin is None or twin.status != "running":
        return None, "not opened: twin_state is not running"
    binary = chromium_binary()
    if binary is None:
        return None, "not opened: chromium is not installed"
    # the page's server must be up before the browser asks for it
    for _ in range(40):
        if await asyncio.to_thread(_get, f"http://127.0.0.1:{ports.twin_http}/"):
            break
        await asyncio.sleep(0.25)
    url = f"http://127.0.0.1:{ports.twin_http}/?sync=1#token={ports.twin_token}"
    log = cfg.out / "run" / "chromium.log"
    with log.open("wb") as f:
        proc = await asyncio.create_subprocess_exec(
            binary,
            *HEADLESS_ARGS,
            "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader",
            "--window-size=1024,700",
            f"--user-data-dir={cfg.out / 'run' / 'chromium-profile'}",
            url,
            stdout=f,
            stderr=asyncio.subprocess.STDOUT,
        )
    return proc, f"headless chromium (software WebGL, ?sync=1) on the twin page; log {log}"


async def run_experiment(
    cfg: ExperimentConfig, progress: Progress | None = None
) -> dict[str, object]:
    """Run the pipeline for `duration_s`; returns what ran (the report reads cfg.out/raw)."""
    (cfg.out / "run").mkdir(parents=True, exist_ok=True)
    (cfg.out / "raw").mkdir(parents=True, exist_ok=True)
    broker = MosquittoBroker(cfg.out / "run" / "mosquitto")
    broker.start()
    model_spec = cfg.delay_model or cfg.scenario
    up = parse_model(model_spec, cfg.seed)
    down = parse_model(model_spec, cfg.seed + 100)
    relay = Relay(broker.host, broker.port, up=up, down=down)
    runs: dict[str, ServiceRun] = {}
    started = time.time_ns()
    browser: asyncio.subprocess.Process | None = None
    render: dict[str, float] | None = None
    browser_status = "off (--no-browser)"
    ports = Ports(0, free_port(), free_port(), secrets.token_urlsafe(24))
    try:
        ports = dataclasses.replace(ports, relay=await relay.start())
        # server side first, so the first samples find their subscribers
        for name in ("latency_probe", "latency_probe_edge", "predictor", "twin_state"):
            await _start(cfg, name, service_env(cfg, name, broker, ports), runs)
        await asyncio.sleep(2.0)
        await _start(cfg, "glove_ingest", service_env(cfg, "glove_ingest", broker, ports), runs)
        if cfg.browser:
            browser, browser_status = await _open_page(cfg, ports, runs)
        # the run's clock starts with the first measured sample (starting a service takes
        # seconds on a loaded machine), or after a minute without one
        waited = time.monotonic()
        while time.monotonic() - waited < 60.0:
            if await asyncio.to_thread(_scrape_count, ports.probe_metrics) > 0:
                break
            ingest = runs.get("glove_ingest")
            if ingest is None or ingest.proc is None or ingest.proc.returncode is not None:
                break
            if progress is not None:
                progress(0.0, "waiting for the first samples")
            await asyncio.sleep(0.25)
        t0 = time.monotonic()
        while (elapsed := time.monotonic() - t0) < cfg.duration_s:
            for run in runs.values():
                if (
                    run.proc is not None
                    and run.proc.returncode is not None
                    and run.status == "running"
                ):
                    run.status = (
                        f"exited early (rc={run.proc.returncode}): {_last_line(run.log)}; "
                        f"see {run.log}"
                    )
            if progress is not None:
                n = await asyncio.to_thread(_scrape_count, ports.probe_metrics)
                progress(elapsed, f"{n} samples measured" if n >= 0 else "probe not answering")
            await asyncio.sleep(0.5)
        if progress is not None:
            progress(cfg.duration_s, "stopping")
        if browser is not None:
            render = await asyncio.to_thread(render_stats, ports)
            if render is None:
                browser_status += "; the page reported no render times"
    finally:
        if browser is not None and browser.returncode is None:
            browser.terminate()
            try:
                await asyncio.wait_for(browser.wait(), 10)
            except TimeoutError:
                browser.kill()
                await browser.wait()
        # the glove first, the recording probe last, so nothing is cut off mid-flight
        for name in (
            "glove_ingest",
            "twin_state",
            "predictor",
            "latency_probe_edge",
            "latency_probe",
        ):
            if name in runs:
                await _stop(runs[name])
        await relay.stop()
        broker.stop()
    info: dict[str, object] = {
        "scenario": cfg.scenario,
        "duration_s": cfg.duration_s,
        "recording": str(cfg.recording),
        "speed": cfg.speed,
        "delay_model": model_spec,
        "emulated_one_way_mean_ms": {"up": up.mean_ms, "down": down.mean_ms},
        # what the draws give a 50 Hz stream once TCP keeps it in order (spikes hold up the
        # messages behind them): the figure the measured mean should be compared with
        "in_order_mean_ms": in_order_mean_ms(
            parse_model(model_spec, cfg.seed + 7), 20.0 / cfg.speed, 20_000
        ),
        "started_ns": started,
        "relay": {d: {"chunks": s.chunks, "bytes": s.bytes} for d, s in relay.stats.items()},
        "services": {
            n: {"status": r.status, "rc": r.rc, "log": str(r.log)} for n, r in runs.items()
        },
        "browser": browser_status,
        "render": render,
    }
    (cfg.out / "run" / "experiment.json").write_text(json.dumps(info, indent=2))
    return info
