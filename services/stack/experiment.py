"""The edge/cloud latency experiment: the whole pipeline on one machine, the glove's link
emulated, the probe recording everything, then the report.

Layout: a private Mosquitto; the emulator in front of it for the *edge host* (glove_ingest, the
arm commander following the glove with its simulated arm, and an edge probe instance that
answers clock pings); the server side (predictor, twin_state and the recording probe) connects
to the broker directly, as Node-RED and the broker share the server in the paper. Every
service is a real `python -m services.<name>` subprocess, planned by `services.stack.plan` (the
same modules, users and env prefixes as `greentwin up`) and run by `services.stack.supervisor`
(the one process manager).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import importlib.util
import json
import re
import secrets
import sys
import time
import urllib.request
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from services.latency_probe.emulator import Relay
from services.latency_probe.netmodel import Scenario, in_order_mean_ms, parse_model
from services.stack.broker import REPO_ROOT, MosquittoBroker, free_port
from services.stack.browser import HEADLESS_ARGS, chromium_binary
from services.stack.machine import Monitor
from services.stack.out_of_sample import DEFAULT_MODEL
from services.stack.plan import SERVICES, Proc, bus_env, command, default_recording, login_env
from services.stack.supervisor import Child, Supervisor
from shared.recordings import SignFilter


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
    arm: str = "arm1"
    # default: the shipped model that never saw people 016-020 (out-of-sample by default)
    predictor_model: Path | None = DEFAULT_MODEL
    browser: bool = False  # open the twin's 3D page in headless chromium to measure render
    signs: SignFilter = "dynamic"  # which takes of the recording are replayed
    # what the CLI found out before the run (the model's people, the replayed people)
    provenance: dict[str, object] = field(default_factory=dict)


# process → (service in the stack's plan, through the emulated link?), in start order: the
# server side first, so the first samples find their subscribers; stopped in reverse.
PIPELINE: dict[str, tuple[str, bool]] = {
    "latency_probe": ("latency_probe", False),
    "latency_probe_edge": ("latency_probe", True),
    "predictor": ("predictor", False),
    "twin_state": ("twin_state", False),
    "arm_commander": ("arm_commander", True),
    "glove_ingest": ("glove_ingest", True),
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
    devtools: int = 0  # the browser's remote-debugging port (to read the page's record)


def max_age_ms(cfg: ExperimentConfig) -> int:
    """Samples older than this are never acted on; the cloud preset's link alone is longer
    than the edge's 100 ms (docs/decisions.md, "age limit")."""
    return 100 if cfg.scenario == "edge" else 400


def arm_config_file(cfg: ExperimentConfig) -> Path:
    """The arm's config for the run: the default arm, its watchdog's halt time set to the age
    limit. In the cloud scenario the glove's samples reach the edge arm through the cloud
    broker (two links, ~170 ms): with the default 100 ms halt time (counted from when a sample
    was sensed) the arm would hold still for the whole run and command nothing."""
    from services.arm_commander.config import DEFAULT

    path = cfg.out / "run" / "arm_config.json"
    halt = max(DEFAULT.halt_after_s, max_age_ms(cfg) / 1e3)
    path.write_text(DEFAULT.model_copy(update={"halt_after_s": halt}).model_dump_json(indent=1))
    return path


def service_env(
    cfg: ExperimentConfig, name: str, broker: MosquittoBroker, ports: Ports
) -> dict[str, str]:
    service, remote = PIPELINE[name]
    _module, user, prefix = SERVICES[service]
    env = {
        **bus_env(broker.host, ports.relay if remote else broker.port, "exp"),
        **login_env(service, broker.passwords[user], log_format="json"),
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
            "GREENTWIN_PROBE_HOST_OF": '{"glove_ingest": "edge", "arm_commander": "edge"}',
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
        # the edge's arm: follows the glove (Real2Digital, the twin's initial mode too) with
        # the simulated servos; its commands are what the same-instant measure scores
        "arm_commander": {
            "GREENTWIN_ARM_STATE_DIR": str(run / "arm_state"),
            "GREENTWIN_ARM_ARM": cfg.arm,
            "GREENTWIN_ARM_GLOVE": cfg.glove,
            "GREENTWIN_ARM_DRIVER": "servo_model",
            "GREENTWIN_ARM_DEFAULT_MODE": "Real2Digital",
            "GREENTWIN_ARM_CONFIG_FILE": str(run / "arm_config.json"),
        },
        "predictor": {"GREENTWIN_PREDICTOR_LINK": cfg.scenario}
        | ({"GREENTWIN_PREDICTOR_MODEL": str(cfg.predictor_model)} if cfg.predictor_model else {}),
        "twin_state": {
            "GREENTWIN_TWIN_HTTP_PORT": str(ports.twin_http),
            "GREENTWIN_TWIN_LATENCY_LINK": cfg.scenario,
            "GREENTWIN_TWIN_TOKENS": json.dumps({ports.twin_token: "viewer"}),
            "GREENTWIN_TWIN_DB_PATH": str(run / "twin_events.sqlite3"),
            "GREENTWIN_TWIN_ARM": cfg.arm,
            "GREENTWIN_TWIN_INITIAL_MODE": "Real2Digital",
        },
        "glove_ingest": {
            "GREENTWIN_GLOVE_SOURCE": "replay",
            "GREENTWIN_GLOVE_REPLAY_PATH": str(cfg.recording),
            "GREENTWIN_GLOVE_REPLAY_SIGNS": cfg.signs,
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


def _status(child: Child) -> str:
    """What became of one process: ran to the end, or exited early and why."""
    if child.proc is None:
        return "not started"
    if child.exits:
        return f"exited early (rc={child.exits[0]}): {_last_line(child.log)}; see {child.log}"
    return "ran" if child.proc.returncode is not None else "running"


async def _open_page(
    cfg: ExperimentConfig, ports: Ports, sup: Supervisor
) -> tuple[asyncio.subprocess.Process | None, str]:
    """Headless chromium on the twin's page (software WebGL), reporting its render times."""
    if "twin_state" not in sup.running():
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
            # only on loopback; the page's own record is read through it at the end
            "--remote-debugging-address=127.0.0.1",
            f"--remote-debugging-port={ports.devtools}",
            url,
            stdout=f,
            stderr=asyncio.subprocess.STDOUT,
        )
    return proc, f"headless chromium (software WebGL, ?sync=1) on the twin page; log {log}"


# The page's record of what each frame showed (`window.greentwin.shown`: {t_ms, shown, raw}).
PAGE_SHOWN_JS = (
    "(() => { const g = window.greentwin; return g && Array.isArray(g.shown) ? g.shown : null; })()"
)


async def read_page_shown(port: int) -> tuple[list[dict[str, object]] | None, str]:
    """What the page says it showed, read over the browser's DevTools port with Playwright
    (None and why when it cannot be read or the page keeps no such record)."""
    try:
        from playwright.async_api import async_playwright
    except ImportError:
        return None, "not reported: playwright is not installed (pip install greentwin[dev])"
    try:
        async with async_playwright() as p:
            browser = await p.chromium.connect_over_cdp(f"http://127.0.0.1:{port}", timeout=15000)
            pages = [pg for ctx in browser.contexts for pg in ctx.pages]
            if not pages:
                return None, "not reported: the browser has no page open"
            got = await pages[0].evaluate(PAGE_SHOWN_JS)
            await browser.close()  # disconnects; the browser itself is ended by its owner
    except Exception as exc:  # the browser's protocol: report, never invent
        return None, f"not reported: could not read the page ({type(exc).__name__}: {exc})"
    if got is None:
        return None, "not reported: the page keeps no window.greentwin.shown record"
    return list(got), f"{len(got)} frames read from window.greentwin.shown"


async def run_experiment(
    cfg: ExperimentConfig, progress: Progress | None = None
) -> dict[str, object]:
    """Run the pipeline for `duration_s`; returns what ran (the report reads cfg.out/raw)."""
    (cfg.out / "run").mkdir(parents=True, exist_ok=True)
    (cfg.out / "raw").mkdir(parents=True, exist_ok=True)
    arm_config_file(cfg)
    broker = MosquittoBroker(cfg.out / "run" / "mosquitto")
    broker.start()
    model_spec = cfg.delay_model or cfg.scenario
    up = parse_model(model_spec, cfg.seed)
    down = parse_model(model_spec, cfg.seed + 100)
    relay = Relay(broker.host, broker.port, up=up, down=down)
    started = time.time_ns()
    browser: asyncio.subprocess.Process | None = None
    render: dict[str, float] | None = None
    browser_status = "off (--no-browser)"
    page_status = "not reported: no browser (--browser)"
    ports = Ports(0, free_port(), free_port(), secrets.token_urlsafe(24), free_port())
    monitor = Monitor()
    monitor.sample_load()
    lag_task: asyncio.Task[None] | None = None
    missing = {n: PIPELINE[n][0] for n in PIPELINE if not available(SERVICES[PIPELINE[n][0]][0])}
    said: list[str] = []
    sup: Supervisor | None = None
    try:
        ports = dataclasses.replace(ports, relay=await relay.start())
        procs = [
            Proc(
                name,
                command(SERVICES[service][0], cfg.python),
                service_env(cfg, name, broker, ports),
            )
            for name, (service, _remote) in PIPELINE.items()
            if name not in missing
        ]
        # one try each: a service that exits early is reported, not restarted
        sup = Supervisor(procs, cfg.out / "run", said.append, max_restarts=0, cwd=REPO_ROOT)
        await sup.start([n for n in PIPELINE if n != "glove_ingest"])
        await asyncio.sleep(2.0)
        await sup.start()
        if cfg.browser:
            browser, browser_status = await _open_page(cfg, ports, sup)
        # the run's clock starts with the first measured sample (starting a service takes
        # seconds on a loaded machine), or after a minute without one
        waited = time.monotonic()
        while time.monotonic() - waited < 60.0:
            if await asyncio.to_thread(_scrape_count, ports.probe_metrics) > 0:
                break
            if "glove_ingest" not in sup.running():
                break
            if progress is not None:
                progress(0.0, "waiting for the first samples")
            await asyncio.sleep(0.25)
        t0 = time.monotonic()
        lag_task = asyncio.create_task(monitor.lag.run(), name="experiment.loop_lag")
        monitor.begin({c.spec.name: c.proc.pid for c in sup.children if c.proc is not None})
        while (elapsed := time.monotonic() - t0) < cfg.duration_s:
            monitor.sample_load()
            if progress is not None:
                n = await asyncio.to_thread(_scrape_count, ports.probe_metrics)
                progress(elapsed, f"{n} samples measured" if n >= 0 else "probe not answering")
            await asyncio.sleep(0.5)
        monitor.end()
        lag_task.cancel()
        if progress is not None:
            progress(cfg.duration_s, "stopping")
        if browser is not None:
            render = await asyncio.to_thread(render_stats, ports)
            if render is None:
                browser_status += "; the page reported no render times"
            shown, page_status = await read_page_shown(ports.devtools)
            if shown is not None:
                (cfg.out / "raw" / "page_shown.json").write_text(json.dumps(shown))
        elif cfg.browser:
            page_status = f"not reported: the browser was {browser_status}"
    finally:
        if lag_task is not None:
            lag_task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await lag_task
        if browser is not None and browser.returncode is None:
            browser.terminate()
            try:
                await asyncio.wait_for(browser.wait(), 10)
            except TimeoutError:
                browser.kill()
                await browser.wait()
        # the glove first, the recording probe last, so nothing is cut off mid-flight
        if sup is not None:
            await sup.stop(one_by_one=True)
        await relay.stop()
        broker.stop()
    services: dict[str, dict[str, object]] = {
        n: {
            "status": f"missing: {SERVICES[s][0]} has no __main__ in this checkout",
            "rc": None,
            "log": None,
        }
        for n, s in missing.items()
    }
    for child in sup.children if sup is not None else []:
        rc = child.proc.returncode if child.proc is not None else None
        services[child.spec.name] = {"status": _status(child), "rc": rc, "log": str(child.log)}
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
        "services": services,
        "browser": browser_status,
        "render": render,
        "page_shown": page_status,
        "signs": cfg.signs,
        "glove": cfg.glove,
        "arm": cfg.arm,
        "predictor_model": str(cfg.predictor_model) if cfg.predictor_model else None,
        "provenance": cfg.provenance,
        "machine": monitor.report(),
    }
    (cfg.out / "run" / "experiment.json").write_text(json.dumps(info, indent=2))
    return info
