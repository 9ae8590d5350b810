"""The experiment's report: Table 1 beside the paper's, Figures 7–9 and 11, the raw CSV.

Reads the probe's raw files (`raw/stages.csv`, `latency.csv`, `trajectory.csv`, `clock.csv`,
`estimates.csv`, `shown.csv`, `arm_commands.csv`) and the page's record (`raw/page_shown.json`)
and writes `report.md`, `summary.json`, `table1.csv` and the PNGs. Numbers that were not
measured (a service not running, the 3D page's render time) are reported as missing, never
filled in. Beside the lags: the same-instant error of every consumer
(`services/stack/same_instant.py`), which people the model saw, and whether the machine
starved the run (`services/stack/machine.py`).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np

from services.latency_probe.alignment import best_lag
from services.latency_probe.netmodel import PAPER_ONE_WAY_MS
from services.stack.machine import judge, warning

PAPER_TABLE1: dict[str, dict[str, float]] = {
    "edge": {"swg_total": 12.33, "network": 20.74, "dt_total": 34.69, "total": 67.76},
    "cloud": {"swg_total": 12.33, "network": 70.68, "dt_total": 34.69, "total": 117.70},
}
JOINT_COLS = ("thumb", "index", "middle", "ring", "little", "palm_x", "palm_y")


def _read(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def _f(x: str | None) -> float | None:
    return float(x) if x not in (None, "") else None


def _stats(values: list[float]) -> dict[str, float] | None:
    if not values:
        return None
    a = np.asarray(values, dtype=np.float64)
    return {
        "n": float(len(a)),
        "mean": float(a.mean()),
        "p50": float(np.percentile(a, 50)),
        "p99": float(np.percentile(a, 99)),
        "sd": float(a.std()),
    }


def _mean(s: dict[str, float] | None) -> float | None:
    return None if s is None else s["mean"]


def _sum(*parts: float | None) -> float | None:
    return None if any(p is None for p in parts) else float(sum(p for p in parts if p is not None))


def summarize(out: Path, warmup_s: float = 3.0) -> dict[str, Any]:
    raw = out / "raw"
    info = json.loads((out / "run" / "experiment.json").read_text())
    scenario = info["scenario"]
    stages = _read(raw / "stages.csv")
    t_first = min((int(r["t_ns"]) for r in stages), default=0)
    cut = t_first + int(warmup_s * 1e9)
    by: dict[tuple[str, str], list[float]] = {}
    for r in stages:
        if int(r["t_ns"]) >= cut:
            by.setdefault((r["stage"], r["link"]), []).append(float(r["ms"]))
    st = {f"{k[0]}:{k[1]}": _stats(v) for k, v in sorted(by.items())}
    render = info.get("render")
    if render:  # the page's scene updates, as the twin collected them (whole run)
        st["render:twin_page"] = {k: render[k] for k in ("n", "mean", "p50", "p99", "sd")}

    def get(stage: str, link: str) -> dict[str, float] | None:
        return st.get(f"{stage}:{link}")

    sensing = get("sensing", "glove_ingest")
    encoding = get("encoding", "glove_ingest")
    # The network figure is the pipeline consumer's (the predictor's receipt) when it ran;
    # the probe's own receipt, an observer sharing the CPU, is the fallback and shown beside.
    to_probe = get("network", "glove_ingest>latency_probe")
    to_predictor = _first(st, "network:glove_ingest>predictor")
    network = to_predictor or to_probe
    prediction = _first(st, "prediction:predictor")
    twin = get("twin_update", "twin_state")
    swg = _sum(_mean(sensing), _mean(encoding))
    dt = _sum(_mean(prediction), _mean(twin))
    if dt is not None and render:
        dt += render["mean"]
    ours = {
        "swg_total": swg,
        "network": _mean(network),
        "dt_total": dt,
        "total": _sum(swg, _mean(network), dt),
    }
    clock = _read(raw / "clock.csv")
    last_clock = clock[-1] if clock else None
    pl = [r for r in _read(raw / "prediction_latency.csv") if int(r["t_ns"]) >= cut]
    eff = [float(r["effective_ms"]) for r in pl]
    horizons = [float(r["horizon_ms"]) for r in pl]
    align = _alignments(raw, cut)
    machine = info.get("machine")
    starved = judge(
        machine,
        _mean(network),
        info.get("in_order_mean_ms"),
    )
    prov = info.get("provenance") or {}
    model = {
        "path": info.get("predictor_model"),
        "kind": (prov.get("model") or {}).get("kind"),
        "people_seen": prov.get("people_seen"),
        "replayed_people": prov.get("replayed_people"),
        "in_sample": prov.get("in_sample"),
    }
    same = same_instant(out, info, cut)
    warnings = [w for w in (prov.get("warning"), warning(starved)) if w]
    return {
        "scenario": scenario,
        "duration_s": info["duration_s"],
        "recording": info["recording"],
        "model": model,
        "same_instant": same,
        "machine": machine,
        "starved": starved,
        "warnings": warnings,
        "run": info,
        "table1": {"ours": ours, "paper": PAPER_TABLE1[scenario]},
        "stages": st,
        "network_one_way": {
            "ours": network,
            "measured_at": "predictor" if to_predictor else "latency_probe",
            "to_probe": to_probe,
            "to_predictor": to_predictor,
            "emulated_mean_ms": info["emulated_one_way_mean_ms"]["up"],
            "in_order_mean_ms": info.get("in_order_mean_ms"),
            "paper_ms": PAPER_ONE_WAY_MS,
        },
        "effective": {
            "horizon_ms": _stats(horizons),
            "effective_ms": _stats(eff),
        },
        "alignment": align,
        "clock": None
        if last_clock is None
        else {
            k: _f(last_clock.get(k))
            for k in ("offset_ms", "uncertainty_ms", "drift_ppm", "drift_uncertainty_ppm", "rtt_ms")
        },
        "dt_includes_render": bool(render),
        "missing": _missing(info, ours, twin, prediction),
    }


def _first(st: dict[str, Any], prefix: str) -> dict[str, float] | None:
    """The series whose name starts with prefix (a predictor shard's link has a suffix)."""
    return next((v for k, v in st.items() if k.startswith(prefix) and v is not None), None)


def _missing(
    info: dict[str, Any], ours: dict[str, float | None], twin: Any, prediction: Any
) -> list[str]:
    out = [
        f"{name}: {s['status']}"
        for name, s in info["services"].items()
        if s["status"] not in ("ran", "running")
    ]
    if prediction is None:
        out.append("prediction stage: no predictions were measured")
    if twin is None:
        out.append("twin_update stage: no twin states were measured")
    if not info.get("render"):
        out.append(
            "render stage: not measured (the 3D page reports its scene-update times to the "
            f"twin only while a browser shows it; browser: {info.get('browser', 'off')})"
        )
    return out


def _truth(raw: Path, info: dict[str, Any]) -> tuple[Any, dict[int, list[float]]]:
    """The recorded hand (the probe's "true" rows) with the replay's take starts, and the
    true angles by seq."""
    from services.glove_ingest.replay import take_start_seqs
    from services.stack.same_instant import Truth
    from shared.recordings import load_recordings

    rows = [r for r in _read(raw / "trajectory.csv") if r["kind"] == "true"]
    t = np.array([int(r["t_ns"]) / 1e6 for r in rows], dtype=np.float64)
    seqs = np.array([int(r["seq"]) for r in rows], dtype=np.float64)
    v = np.array([[float(r[j]) for j in JOINT_COLS] for r in rows], dtype=np.float64)
    by_seq = {int(s): list(x) for s, x in zip(seqs, v, strict=True)}
    starts: list[float] = []
    try:  # the replay numbers its samples from 0 over the takes in this order, looped
        lengths = [len(tk) for tk in load_recordings([info["recording"]], info.get("signs", "all"))]
    except (OSError, ValueError):
        lengths = []
    if lengths and len(t) >= 2:
        first, total = take_start_seqs(lengths)  # one seq left out between takes
        lo, hi = int(seqs.min()), int(seqs.max())
        loops = range(lo // total, hi // total + 1)
        start_seqs = [k * total + f for k in loops for f in first if lo <= k * total + f <= hi]
        order = np.argsort(seqs)
        starts = list(np.interp(start_seqs, seqs[order], t[order]))
    return Truth.build(t, v.reshape(-1, len(JOINT_COLS)), starts), by_seq


def same_instant(out: Path, info: dict[str, Any], cut_ns: int) -> list[dict[str, Any]]:
    """Every consumer against the recorded hand at the same instant (after warm-up)."""
    from services.arm_commander.config import ArmConfig
    from services.stack import same_instant as si

    raw = out / "raw"
    truth, by_seq = _truth(raw, info)
    window = 2.0 * float(info.get("in_order_mean_ms") or 0.0) + 100.0
    norm = None
    why = ""
    try:
        from services.predictor.model import PredictorModel

        norm = PredictorModel.load(Path(info["predictor_model"])).normalizer
    except Exception as exc:  # no model, no normalization: say so rather than invent one
        why = f"not scored: the model's normalization could not be read ({exc})"
    results: list[dict[str, Any]] = []
    cut_ms = cut_ns / 1e6
    # twin_state: every state it published, per hand
    rows = [
        r
        for r in _read(raw / "shown.csv")
        if r["consumer"] == "twin_state" and int(r["t_ns"]) >= cut_ns
    ]
    if norm is None:
        results.append(si.not_reported("twin_state", why))
    elif not rows:
        results.append(si.not_reported("twin_state", "not reported: no twin states recorded"))
    else:
        t, s, r_ = _hand_arrays(rows)
        res = si.score_hand("twin_state", t, s, r_, truth, norm, take_window_ms=window)
        res["shown_from"] = _sources(rows)
        results.append(res)
    # the page: only with --browser, from what the page recorded (its twin's clock = ours)
    if info.get("browser", "").startswith("headless"):
        page = raw / "page_shown.json"
        status = str(info.get("page_shown") or "not reported")
        if norm is None:
            results.append(si.not_reported("page", why))
        elif not page.exists():
            results.append(si.not_reported("page", status))
        else:
            frames = [f for f in json.loads(page.read_text()) if float(f["t_ms"]) >= cut_ms]
            t = np.array([float(f["t_ms"]) for f in frames], dtype=np.float64)
            s = _angle_rows([f.get("shown") for f in frames])
            r_ = _angle_rows([f.get("raw") for f in frames])
            res = si.score_hand("page", t, s, r_, truth, norm, take_window_ms=window)
            res["frames_read"] = len(frames)
            results.append(res)
    # the arm commander: every command that followed the glove, at its reach instant
    cmds = [r for r in _read(raw / "arm_commands.csv") if int(r["t_ns"]) >= cut_ns]
    if not cmds:
        results.append(
            si.not_reported(
                "arm_commander",
                "not reported: no arm commands recorded (a halted arm or one in "
                "Digital2Digital sends none; see run/arm_commander.log)",
            )
        )
    else:
        own = out / "run" / "arm_config.json"
        config = ArmConfig.load(own if own.exists() else None)
        arm = si.arm_rows(cmds, by_seq, config)
        if not len(arm.t_reach_ms):
            results.append(
                si.not_reported("arm_commander", "not reported: no command followed the glove")
            )
        else:
            results.append(si.score_arm(arm, truth, config, take_window_ms=window))
    return results


def _hand_arrays(rows: list[dict[str, str]]) -> tuple[Any, Any, Any]:
    def col(prefix: str) -> Any:
        return np.array(
            [[float(r[f"{prefix}{j}"]) if r[f"{prefix}{j}"] else np.nan for j in JOINT_COLS]
             for r in rows],
            dtype=np.float64,
        )  # fmt: skip

    t = np.array([int(r["t_ns"]) / 1e6 for r in rows], dtype=np.float64)
    return t, col("s_"), col("r_")


def _angle_rows(rows: list[Any]) -> Any:
    """Seven angles a row; a missing or malformed one becomes NaN (left out by the scorer)."""
    out = np.full((len(rows), len(JOINT_COLS)), np.nan)
    for i, row in enumerate(rows):
        if isinstance(row, list) and len(row) == len(JOINT_COLS):
            try:
                out[i] = [float(x) for x in row]
            except (TypeError, ValueError):
                continue
    return out


def _sources(rows: list[dict[str, str]]) -> str:
    kinds = {r["source"] for r in rows}
    return kinds.pop() if len(kinds) == 1 else "mixed"


def _alignments(raw: Path, cut: int) -> dict[str, Any]:
    traj = [r for r in _read(raw / "trajectory.csv") if int(r["t_ns"]) >= cut]
    kinds: dict[str, tuple[list[float], list[list[float]]]] = {}
    for r in traj:
        t, v = kinds.setdefault(r["kind"], ([], []))
        t.append(int(r["t_ns"]) / 1e6)
        v.append([float(r[j]) for j in JOINT_COLS])
    out: dict[str, Any] = {}
    if "true" not in kinds:
        return out
    tt, tv = (np.asarray(x, dtype=np.float64) for x in kinds["true"])
    # without prediction: each real sample shown when it reached the server
    arrived = {int(r["seq"]): int(r["t_ns"]) / 1e6 for r in _read(raw / "latency.csv")}
    seqs = [int(r["seq"]) for r in traj if r["kind"] == "true"]
    pairs = [(arrived[s], i) for i, s in enumerate(seqs) if s in arrived]
    if pairs:
        at = np.array([p[0] for p in pairs])
        av = tv[[p[1] for p in pairs]]
        out["real_on_arrival"] = _al(tt, tv, at, av)
    for kind in ("predicted", "shown_predicted", "shown_real"):
        if kind in kinds:
            st, sv = (np.asarray(x, dtype=np.float64) for x in kinds[kind])
            out[kind] = _al(tt, tv, st, sv)
    if "shown_predicted" in kinds or "shown_real" in kinds:
        ts = [
            (t, v)
            for k in ("shown_predicted", "shown_real")
            if k in kinds
            for t, v in zip(*kinds[k], strict=True)
        ]
        ts.sort(key=lambda p: p[0])
        out["twin_shown"] = _al(tt, tv, np.array([p[0] for p in ts]), np.array([p[1] for p in ts]))
    return out


def _al(tt: Any, tv: Any, st: Any, sv: Any) -> dict[str, float] | None:
    a = best_lag(tt, tv, st, sv, lags_ms=np.arange(-200.0, 401.0, 1.0))
    if a is None:
        return None
    return {
        "lag_ms": a.lag_ms,
        "rmse_deg": a.rmse_deg,
        "rmse_at_zero_deg": a.rmse_at_zero_deg,
        "n": float(a.n),
    }


def _fmt(x: float | None) -> str:
    return "—" if x is None else f"{x:.2f}"


def markdown(summary: dict[str, Any], figures: list[Path]) -> str:
    scen = summary["scenario"]
    ours, paper = summary["table1"]["ours"], summary["table1"]["paper"]
    run = summary["run"]
    net_at = summary["network_one_way"]["measured_at"]
    rows = [
        ("SWG total (sensing + ingest encode/publish)", "swg_total"),
        (f"Network latency (one-way, ingest → {net_at})", "network"),
        (
            "Digital Twin total (prediction + twin update + render)"
            if summary.get("dt_includes_render")
            else "Digital Twin total (prediction + twin update; render not measured)",
            "dt_total",
        ),
        ("Total delay", "total"),
    ]
    model = summary.get("model") or {}
    seen = model.get("people_seen")
    lines = [
        f"# Latency experiment — {scen}",
        "",
        *(f"> **{w}**\n" for w in summary.get("warnings", [])),
        f"Model `{model.get('path')}`, which saw people "
        f"{', '.join(seen) if seen else '(its provenance names none)'}; replayed "
        f"{', '.join(model.get('replayed_people') or ['?'])} "
        f"({'IN-SAMPLE' if model.get('in_sample') else 'out-of-sample'}).",
        "",
        f"Recording `{run['recording']}` ({run.get('signs', 'all')} signs) at {run['speed']}× "
        f"for {run['duration_s']:.0f} s; "
        f"emulated link `{run['delay_model']}` "
        f"(mean {run['emulated_one_way_mean_ms']['up']:.2f} ms each direction) between the edge "
        "host (glove_ingest, edge probe) and the broker.",
        "",
        f"## Table 1 — average total service delay (ms), {scen}",
        "",
        "| delay | ours | paper |",
        "|---|---:|---:|",
        *(f"| {label} | {_fmt(ours[key])} | {_fmt(paper[key])} |" for label, key in rows),
        "",
        "Network one-way (mean ms) as the predictor received it: "
        f"{_fmt(_mean(summary['network_one_way']['to_predictor']))}; as the probe (an observer "
        f"on the same CPUs) received it: {_fmt(_mean(summary['network_one_way']['to_probe']))}; "
        f"emulated link mean {summary['network_one_way']['emulated_mean_ms']:.2f} per draw, "
        f"{_fmt(summary['network_one_way']['in_order_mean_ms'])} expected for a 50 Hz stream "
        "kept in order by TCP (a spike holds up the messages behind it).",
        "",
        "## Every stage (ms, after warm-up)",
        "",
        "| stage:link | n | mean | p50 | p99 | sd |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for name, s in summary["stages"].items():
        if s is not None:
            lines.append(
                f"| {name} | {s['n']:.0f} | {s['mean']:.3f} | {s['p50']:.3f} | {s['p99']:.3f} "
                f"| {s['sd']:.3f} |"
            )
    eff = summary["effective"]
    lines += ["", "## Effective latency with prediction (Figure 11)", ""]
    if eff["effective_ms"]:
        lines.append(
            f"Per prediction, one-way latency to the predictor − the horizon it used: horizon "
            f"mean {eff['horizon_ms']['mean']:.1f} ms; effective latency mean "
            f"{eff['effective_ms']['mean']:.2f} ms, p50 {eff['effective_ms']['p50']:.2f} ms, "
            f"p99 {eff['effective_ms']['p99']:.2f} ms."
        )
    else:
        lines.append("No predictions were measured: no effective latency.")
    lines += [
        "",
        "Measured honestly — the lag that best aligns a shown trajectory with the true hand "
        "(negative: shown ahead of time), and the RMS error left after alignment:",
        "",
        "| shown trajectory | lag (ms) | RMSE after alignment (°) | RMSE at zero lag (°) | n |",
        "|---|---:|---:|---:|---:|",
    ]
    names = {
        "real_on_arrival": "real samples as they reach the server (no prediction)",
        "predicted": "predictions as they reach the server",
        "twin_shown": "what the twin showed (twin/state)",
        "shown_predicted": "twin, when it showed a prediction",
        "shown_real": "twin, when it showed a real sample",
    }
    for key, label in names.items():
        a = summary["alignment"].get(key)
        if a:
            lines.append(
                f"| {label} | {a['lag_ms']:.0f} | {a['rmse_deg']:.2f} "
                f"| {a['rmse_at_zero_deg']:.2f} | {a['n']:.0f} |"
            )
    lines += _same_instant_md(summary.get("same_instant") or [])
    lines += _machine_md(summary)
    clock = summary["clock"]
    if clock:
        lines += [
            "",
            f"Clock offset of the edge host (estimated over the emulated link): "
            f"{clock['offset_ms']:.3f} ± {clock['uncertainty_ms']:.3f} ms, drift "
            f"{clock['drift_ppm']:.1f} ± {_fmt(clock['drift_uncertainty_ppm'])} ppm, "
            f"last ping RTT {clock['rtt_ms']:.2f} ms "
            "(one host: the true offset is 0).",
        ]
    lines += ["", f"Render: {run.get('browser', 'off')}."]
    if run.get("render"):
        r = run["render"]
        lines.append(
            f"Scene update (apply one state and render once): mean {r['mean']:.2f} ms, "
            f"p50 {r['p50']:.2f}, p99 {r['p99']:.2f} over {r['n']:.0f} updates; frame interval "
            f"p50 {r['frame_p50_ms']:.1f} ms; WebGL {'on' if r['webgl'] else 'off'}."
        )
    lines += ["", "## Not measured / missing", ""]
    lines += [f"- {m}" for m in summary["missing"]] or ["- nothing"]
    lines += ["", "## Files", ""]
    lines += [f"- `{p.name}`" for p in figures]
    lines += ["- `raw/*.csv`: every observation; `run/*.log`: each service's log", ""]
    return "\n".join(lines)


SAME_INSTANT_NAMES = {
    "twin_state": "twin_state (every state published, per hand)",
    "page": "the 3D page (every frame it reported)",
    "arm_commander": "arm commander (every glove command, at its reach instant)",
}


def _cell(x: dict[str, Any] | None, key: str, fmt: str) -> str:
    return "—" if x is None else format(x[key], fmt)


def _same_instant_md(items: list[dict[str, Any]]) -> list[str]:
    lines = [
        "",
        "## Same-instant error",
        "",
        "Each consumer against the recorded hand at the same instant (clock-corrected): what it "
        "showed or commanded (**shown**), and what showing the newest real sample would have "
        "given (**raw**). MSE normalized as in `greentwin predictor evaluate` (the arm: by each "
        "joint's range), RMSE in degrees. Within takes: without the instants soon after the "
        "replay jumps to a new take.",
        "",
        "| consumer | n | MSE shown | MSE raw | shown ÷ raw | RMSE shown (°) | RMSE raw (°) "
        "| within takes: n, shown ÷ raw |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for c in items:
        name = SAME_INSTANT_NAMES.get(c["consumer"], c["consumer"])
        if c.get("shown") is None:
            lines.append(f"| {name} | 0 | {c.get('not_reported', 'not reported')} | | | | | |")
            continue
        ratio = c.get("shown_vs_raw")
        w = c.get("within_takes") or {}
        wr = w.get("shown_vs_raw")
        lines.append(
            f"| {name} | {c['n']} | {_cell(c['shown'], 'mse', '.6f')} "
            f"| {_cell(c['raw'], 'mse', '.6f')} | {'—' if ratio is None else f'{ratio:.2f}'} "
            f"| {_cell(c['shown'], 'rmse_deg', '.2f')} | {_cell(c['raw'], 'rmse_deg', '.2f')} "
            f"| {w.get('n', '—')}, {'—' if wr is None else f'{wr:.2f}'} |"
        )
    arm = next((c for c in items if c["consumer"] == "arm_commander" and c.get("shown")), None)
    if arm is not None:
        cmd = arm.get("commanded")
        aim_from = (
            "the commander"
            if arm["aim_from"] == "fields"
            else "the sample each command acted on (the commander sends no aim)"
        )
        lines += [
            "",
            f"Arm: joints {', '.join(arm['joints'])}; aim from {aim_from}"
            f"; the joints actually sent (after smoothing and limits): MSE "
            f"{_cell(cmd, 'mse', '.6f')}, RMSE {_cell(cmd, 'rmse_deg', '.2f')}°.",
        ]
    return lines


def _machine_md(summary: dict[str, Any]) -> list[str]:
    m = summary.get("machine")
    if not m:
        return []
    st = summary.get("starved") or {}
    ls, le = m.get("load_start") or [float("nan")] * 3, m.get("load_end") or [float("nan")] * 3
    lag = m.get("loop_lag")
    lines = [
        "",
        "## The machine",
        "",
        f"{m.get('cores')} cores; load average {ls[0]:.2f} / {ls[1]:.2f} / {ls[2]:.2f} at the "
        f"start, {le[0]:.2f} / {le[1]:.2f} / {le[2]:.2f} at the end, 1-min max "
        f"{m.get('load1_max') or float('nan'):.2f}. "
        + (
            f"The experiment's event loop (the relay): timer lag p50 {lag['p50_ms']:.2f} ms, "
            f"p99 {lag['p99_ms']:.2f}, max {lag['max_ms']:.1f}. "
            if lag
            else ""
        )
        + ("**Starved** (see the warning above)." if st.get("starved") else "Not starved."),
        "",
        "| process | CPU (s) | CPU share | waited for a CPU (ms) | per slice (ms) | wait share |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for name, p in (m.get("processes") or {}).items():
        lines.append(
            f"| {name} | {p['cpu_s']:.2f} | {100 * p['cpu_share']:.0f} % | {p['wait_ms']:.0f} "
            f"| {p['wait_per_slice_ms']:.2f} | {100 * p['wait_share']:.0f} % |"
        )
    return lines


def build(out: Path, warmup_s: float = 3.0) -> dict[str, Any]:
    """Write the whole report folder; returns the summary."""
    from services.stack import figures

    summary = summarize(out, warmup_s)
    paths = figures.write_all(out, summary)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str))
    with (out / "table1.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["delay", "ours_ms", "paper_ms", "scenario"])
        for key, val in summary["table1"]["ours"].items():
            w.writerow(
                [
                    key,
                    "" if val is None else f"{val:.3f}",
                    summary["table1"]["paper"][key],
                    summary["scenario"],
                ]
            )
    (out / "report.md").write_text(markdown(summary, paths))
    return summary


def combine(edge_dir: Path, cloud_dir: Path, out: Path) -> str:
    """Table 1 in the paper's layout (edge and cloud side by side) and a joint Figure 9."""
    from services.stack import figures

    edge = json.loads((edge_dir / "summary.json").read_text())
    cloud = json.loads((cloud_dir / "summary.json").read_text())
    out.mkdir(parents=True, exist_ok=True)
    figures.fig9_both(out / "fig9_network_one_way.png", edge, cloud)
    rows = [
        ("SWG total", "swg_total"),
        ("Network latency", "network"),
        ("Digital Twin total", "dt_total"),
        ("Total delay", "total"),
    ]
    lines = [
        "| delays (ms) | edge, ours | edge, paper | cloud, ours | cloud, paper |",
        "|---|---:|---:|---:|---:|",
    ]
    for label, key in rows:
        e, c = edge["table1"]["ours"], cloud["table1"]["ours"]
        lines.append(
            f"| {label} | {_fmt(e[key])} | {_fmt(PAPER_TABLE1['edge'][key])} "
            f"| {_fmt(c[key])} | {_fmt(PAPER_TABLE1['cloud'][key])} |"
        )
    for name, summ in (("edge", edge), ("cloud", cloud)):
        if summ["scenario"] != name:
            lines.append(f"\nNote: the {name} column comes from a {summ['scenario']} run.")
    text = "\n".join(lines) + "\n"
    (out / "table1.md").write_text(text)
    return text
