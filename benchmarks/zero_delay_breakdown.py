"""Where the same-instant error of a latency experiment comes from (issue 16), from its OUT.

    python benchmarks/zero_delay_breakdown.py OUT [--no-replay] [--json FILE]

OUT is the folder `greentwin experiment latency --out OUT` wrote. Printed:

1. **The machine**: load average and the starved verdict (numbers from a starved run measure
   the machine as much as the pipeline).
2. **What the predictor received and served**: the recorded samples, the holes in their seqs
   (between takes the replay leaves one out), the predictions by what was served at the
   headline, the hold-last ones (no trajectory: a window of one sample) and where in a take.
3. **The predictor, live against offline**: every point of every live trajectory against the
   recorded hand `k` samples after its base, as a fraction of hold's error (the newest sample
   held) — beside the same stream replayed offline through the real `Predictor` (the service's
   own class, no bus), which is what the live predictor would have served had it received
   every sample at once. A live column worse than the offline one means the predictor did not
   get (or use) what it was sent.
4. **Each consumer** (twin_state, the page with `--browser`, the arm commander): shown ÷ raw
   (the normalized MSE of `services/stack/same_instant.py`, the report's measure), per joint,
   per age of the newest real sample at the instant shown, and for the twin per how much older
   the trajectory's base was than that sample (0: its own prediction; 20 ms: the sample came
   before the prediction made from it). Within takes: without the instants after a take's
   start (the report's `within_takes`), where no consumer can foresee the replay's jump.

Needs `raw/predictions.csv` and the `base_lag_ms` column of `raw/shown.csv` (runs from this
version on) for the trajectory rows and the base split; older runs get the headline only.
"""

from __future__ import annotations

import argparse
import asyncio
import csv
import json
import sys
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from services.stack import same_instant as si  # noqa: E402
from services.stack.report import _truth  # noqa: E402
from shared.schemas import JOINTS  # noqa: E402

F64 = npt.NDArray[np.float64]
STEP_MS = 20.0
AGE_BUCKETS = ((0, 20), (20, 30), (30, 40), (40, 60), (60, 100), (100, 200), (200, 10_000))


def read(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def wrap(x: F64) -> F64:
    out: F64 = (x + 180.0) % 360.0 - 180.0
    return out


class Stream:
    """The recorded hand as the probe saw it: seq → (t ms, angles), in seq order."""

    def __init__(self, raw: Path, info: dict[str, Any]) -> None:
        rows = [r for r in read(raw / "trajectory.csv") if r["kind"] == "true"]
        seqs = sorted(int(r["seq"]) for r in rows)
        if len(seqs) > 200 and seqs[-1] - seqs[0] + 1 == len(seqs):
            # not one seq left out in the whole run: a replay from before takes were kept
            # apart (takes back to back, numbered straight through)
            import services.glove_ingest.replay as replay

            def joined(lengths: Sequence[int]) -> tuple[list[int], int]:
                return [sum(lengths[:i]) for i in range(len(lengths))], sum(lengths)

            keep, replay.take_start_seqs = replay.take_start_seqs, joined  # type: ignore[assignment]
            try:
                self.truth, by_seq = _truth(raw, info)
            finally:
                replay.take_start_seqs = keep  # type: ignore[assignment]
            self.joined = True
        else:
            self.truth, by_seq = _truth(raw, info)
            self.joined = False
        self.t_by_seq = {int(r["seq"]): int(r["t_ns"]) / 1e6 for r in rows}
        self.v_by_seq = {int(s): np.asarray(v, dtype=np.float64) for s, v in by_seq.items()}
        self.seqs = np.array(sorted(self.v_by_seq), dtype=np.int64)
        starts = self.truth.take_starts_ms
        # seq → index of its take (a take start is a seq the replay began a take with)
        t = np.array([self.t_by_seq[int(s)] for s in self.seqs])
        self.take = np.searchsorted(starts, t + 1e-6, side="right") if len(starts) else t * 0
        self.take_by_seq = dict(zip(self.seqs.tolist(), self.take.tolist(), strict=True))
        first: dict[int, int] = {}
        for s, k in zip(self.seqs.tolist(), self.take.tolist(), strict=True):
            first.setdefault(k, s)
        self.pos_by_seq = {s: s - first[k] for s, k in self.take_by_seq.items()}

    def same_take(self, a: int, b: int) -> bool:
        ta, tb = self.take_by_seq.get(a), self.take_by_seq.get(b)
        return ta is not None and ta == tb


def load_predictions(raw: Path) -> list[dict[str, Any]]:
    """Every prediction the probe recorded: seq, predictor, points {k: angles} (k in steps)."""
    out: list[dict[str, Any]] = []
    rows = read(raw / "predictions.csv")
    if rows:
        for r in rows:
            pts = {
                round(p[0] / STEP_MS): np.asarray(p[1:], dtype=np.float64)
                for p in json.loads(r["points"])
            }
            out.append({"seq": int(r["seq"]), "predictor": r["predictor"], "points": pts})
        return out
    # older runs: the headline only
    horizon = {int(r["seq"]): float(r["horizon_ms"]) for r in read(raw / "prediction_latency.csv")}
    for r in read(raw / "trajectory.csv"):
        if r["kind"] != "predicted":
            continue
        seq = int(r["seq"])
        k = round(horizon.get(seq, 0.0) / STEP_MS)
        v = np.asarray([float(r[j]) for j in JOINTS], dtype=np.float64)
        out.append({"seq": seq, "predictor": "?", "points": {k: v} if k else {}})
    return out


def offline_predictions(stream: Stream, model_path: Path) -> list[dict[str, Any]]:
    """The same stream through the service's own `Predictor`, every sample, in seq order."""
    from services.predictor.engine import ModelBook
    from services.predictor.model import PredictorModel
    from services.predictor.service import Predictor
    from services.predictor.settings import PredictorSettings
    from shared.schemas import GloveSample, HandAngles, Prediction

    class Sink:
        identity, instance, site = "predictor", "main", "offline"

        def __init__(self) -> None:
            self.got: list[Prediction] = []

        async def publish(self, _spec: object, msg: Prediction, **_: str) -> bool:
            self.got.append(msg)
            return True

        def subscribe(self, *_: object, **__: object) -> None:
            return None

    async def run() -> list[dict[str, Any]]:
        sink = Sink()
        model = PredictorModel.load(model_path)
        settings = PredictorSettings(model=model_path, horizon_ms=20.0)
        p = Predictor(sink, settings, ModelBook(model))  # type: ignore[arg-type]
        out: list[dict[str, Any]] = []
        for seq in stream.seqs.tolist():
            a = stream.v_by_seq[seq].copy()
            a[:5] = np.clip(a[:5], 0.0, 45.0)
            a[5:] = 180.0 - np.mod(180.0 - a[5:], 360.0)
            s = GloveSample(
                glove="g",
                seq=seq,
                t_sense_ns=round(stream.t_by_seq[seq] * 1e6),
                hand=HandAngles.from_array(a),
                source="replay",
            )
            await p.on_sample(s, {"glove": "g"})
            await p.flush()
            for m in sink.got:
                pts = {
                    round((q.t_target_ns - m.t_sense_ns) / 1e6 / STEP_MS): q.hand.as_array()
                    for q in m.points
                }
                out.append({"seq": m.seq, "predictor": m.predictor, "points": pts})
            sink.got.clear()
        return out

    return asyncio.run(run())


def step_errors(
    preds: Sequence[dict[str, Any]], stream: Stream, span: F64
) -> dict[int, tuple[F64, F64, list[int]]]:
    """Per step k: squared normalized errors of the points and of hold, and the base seqs."""
    acc: dict[int, tuple[list[F64], list[F64], list[int]]] = {}
    for p in preds:
        s = p["seq"]
        base = stream.v_by_seq.get(s)
        if base is None:
            continue
        for k, v in p["points"].items():
            target = stream.v_by_seq.get(s + k)
            if target is None or not stream.same_take(s, s + k):
                continue
            e, h = v - target, base - target
            e[5:], h[5:] = wrap(e[5:]), wrap(h[5:])
            got = acc.setdefault(k, ([], [], []))
            got[0].append((e / span) ** 2)
            got[1].append((h / span) ** 2)
            got[2].append(s)
    return {k: (np.array(a), np.array(b), c) for k, (a, b, c) in sorted(acc.items())}


def fmt_joints(x: F64) -> str:
    return " ".join(f"{JOINTS[i][:5]} {v:.2f}" for i, v in enumerate(x))


def ratio(a: F64, b: F64) -> float:
    return float(a.mean() / b.mean()) if len(a) and b.mean() > 0 else float("nan")


def consumer_rows(
    name: str,
    t: F64,
    shown: F64,
    raw: F64,
    age: F64,
    stream: Stream,
    norm: Any,
    window_ms: float,
    extra: dict[str, npt.NDArray[np.bool_]] | None = None,
) -> dict[str, Any]:
    """The report's measure on every instant, within takes, per age bucket and `extra` split."""
    res: dict[str, Any] = {"consumer": name}
    full = si.score_hand(name, t, shown, raw, stream.truth, norm, take_window_ms=window_ms)
    res["all"] = {"n": full["n"], "shown_vs_raw": full["shown_vs_raw"]}
    inside = ~stream.truth.after_take_start(t, window_ms)
    within = full["within_takes"]
    res["within_takes"] = {"n": within["n"], "shown_vs_raw": within["shown_vs_raw"]}
    if within["n"]:
        res["within_takes"]["by_joint"] = {
            j: within["shown"]["mse_by_joint"][j] / within["raw"]["mse_by_joint"][j]
            for j in JOINTS
            if within["raw"]["mse_by_joint"][j] > 0
        }
        res["within_takes"]["rmse_deg"] = {
            "shown": within["shown"]["rmse_deg_by_joint"],
            "raw": within["raw"]["rmse_deg_by_joint"],
        }
    rows = []
    for lo, hi in AGE_BUCKETS:
        m = inside & (age >= lo) & (age < hi)
        if m.sum() < 5:
            continue
        got = si.score_hand(name, t[m], shown[m], raw[m], stream.truth, norm)
        if got["n"]:
            rows.append(
                {"age_ms": f"{lo}-{hi}", "n": got["n"], "raw_mse": got["raw"]["mse"],
                 "shown_vs_raw": got["shown_vs_raw"]}
            )  # fmt: skip
    res["by_age"] = rows
    for label, mask in (extra or {}).items():
        m = inside & mask
        got = si.score_hand(name, t[m], shown[m], raw[m], stream.truth, norm) if m.any() else None
        if got and got["n"]:
            res.setdefault("by_base", []).append(
                {"base": label, "n": got["n"], "raw_mse": got["raw"]["mse"],
                 "shown_vs_raw": got["shown_vs_raw"]}
            )  # fmt: skip
    return res


def print_consumer(res: dict[str, Any]) -> None:
    a, w = res["all"], res["within_takes"]
    print(
        f"\n{res['consumer']}: all n={a['n']} shown/raw {a['shown_vs_raw']:.3f}; "
        f"within takes n={w['n']} shown/raw {w['shown_vs_raw']:.3f}"
    )
    if "by_joint" in w:
        print(
            "  within takes, per joint shown/raw: "
            + fmt_joints(np.array(list(w["by_joint"].values())))
        )
        rs, rr = w["rmse_deg"]["shown"], w["rmse_deg"]["raw"]
        print(
            "  RMSE shown (raw), deg: "
            + " ".join(f"{j[:5]} {rs[j]:.2f} ({rr[j]:.2f})" for j in JOINTS)
        )
    print(f"  {'age of the newest sample (ms)':<32}{'n':>6}{'raw MSE':>11}{'shown/raw':>11}")
    for r in res["by_age"]:
        print(f"  {r['age_ms']:<32}{r['n']:>6}{r['raw_mse']:>11.6f}{r['shown_vs_raw']:>11.3f}")
    for r in res.get("by_base", []):
        print(f"  base {r['base']:<27}{r['n']:>6}{r['raw_mse']:>11.6f}{r['shown_vs_raw']:>11.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--model", type=Path, help="default: the run's model")
    ap.add_argument("--no-replay", action="store_true", help="skip the offline replay")
    ap.add_argument("--json", type=Path, help="also write the numbers here")
    args = ap.parse_args()
    out: Path = args.out
    raw = out / "raw"
    summary = json.loads((out / "summary.json").read_text())
    info = summary["run"]
    from services.predictor.model import PredictorModel

    model_path = args.model or Path(info["predictor_model"])
    norm = PredictorModel.load(model_path).normalizer
    span = np.asarray(norm.hi) - np.asarray(norm.lo)
    result: dict[str, Any] = {"out": str(out), "scenario": summary["scenario"]}

    st = summary.get("starved", {})
    load = st.get("load", {})
    print(
        f"{out}: {summary['scenario']}, {summary['duration_s']:.0f} s, {summary['recording']}; "
        f"load {load.get('load_start', ['?'])[0]:.2f} → {load.get('load_end', ['?'])[0]:.2f} "
        f"(max {load.get('load1_max', float('nan')):.2f}) on {load.get('cores', '?')} cores; "
        f"starved: {st.get('starved')} {'; '.join(st.get('reasons', []))}"
    )

    stream = Stream(raw, info)
    holes = np.diff(stream.seqs) - 1
    n_takes = len(set(stream.take.tolist()))
    print("\n1. What the predictor received and served")
    print(
        f"  recorded samples {len(stream.seqs)} (seq {stream.seqs[0]}–{stream.seqs[-1]}), "
        f"{n_takes} takes; seq holes {int((holes > 0).sum())} ({int(holes.sum())} seqs)"
        + (
            "; takes back to back, numbered straight through (a replay before 2026-12)"
            if stream.joined
            else ""
        )
    )
    live = load_predictions(raw)
    names = Counter(p["predictor"] for p in live)
    holdlast = [p for p in live if not p["points"]]
    pos = Counter(min(stream.pos_by_seq.get(p["seq"], -1), 20) for p in holdlast)
    print(f"  predictions {len(live)}: " + ", ".join(f"{k} {v}" for k, v in names.most_common()))
    print(
        f"  hold-last (no trajectory) {len(holdlast)}, by position in the take (20 = later): "
        + ", ".join(f"{k}: {v}" for k, v in sorted(pos.items()))
    )
    logs = out / "run" / "predictor.log"
    restarts = Counter()
    if logs.exists():
        for line in logs.read_text().splitlines():
            if '"window_restarted"' in line:
                restarts[json.loads(line).get("why", "?")] += 1
    print(f"  window restarts in predictor.log: {dict(restarts)} (takes: {n_takes})")
    result["predictor"] = {
        "samples": len(stream.seqs), "takes": n_takes, "predictions": len(live),
        "served": dict(names), "hold_last": len(holdlast), "restarts": dict(restarts),
    }  # fmt: skip

    print("\n2. The predictor's trajectory against the recorded hand (÷ hold)")
    lv = step_errors(live, stream, span)
    off = (
        step_errors(offline_predictions(stream, model_path), stream, span)
        if not args.no_replay
        else {}
    )
    print(f"  {'step':<8}{'n live':>8}{'live':>8}{'n offline':>11}{'offline':>9}")
    rows = []
    for k in sorted(set(lv) | set(off)):
        a = lv.get(k)
        b = off.get(k)
        ra = ratio(a[0], a[1]) if a else float("nan")
        rb = ratio(b[0], b[1]) if b else float("nan")
        na, nb = len(a[0]) if a else 0, len(b[0]) if b else 0
        print(f"  {20 * k:>4} ms{na:>8}{ra:>8.3f}{nb:>11}{rb:>9.3f}")
        rows.append({"step_ms": 20 * k, "live": ra, "offline": rb})
    for label, d in (("live", lv), ("offline", off)):
        if 1 in d:
            e, h, _ = d[1]
            print(
                f"  20 ms per joint, {label}: "
                + fmt_joints(e.mean(0) / np.maximum(h.mean(0), 1e-15))
            )
    result["steps"] = rows

    print("\n3. Each consumer against the recorded hand at the same instant")
    window = 2.0 * float(info.get("in_order_mean_ms") or 0.0) + 100.0
    cut = stream.t_by_seq[int(stream.seqs[0])] + 3000.0
    consumers = []
    shown_rows = [r for r in read(raw / "shown.csv") if r["consumer"] == "twin_state"]
    shown_rows = [r for r in shown_rows if int(r["t_ns"]) / 1e6 >= cut]
    if shown_rows:
        t = np.array([int(r["t_ns"]) / 1e6 for r in shown_rows])
        s = np.array([[float(r[f"s_{j}"]) for j in JOINTS] for r in shown_rows])
        rr = np.array([[float(r[f"r_{j}"] or "nan") for j in JOINTS] for r in shown_rows])
        seq = [int(r["seq"]) if r["seq"] else -1 for r in shown_rows]
        age = t - np.array([stream.t_by_seq.get(q, np.nan) for q in seq])
        lag = np.array([float(r.get("base_lag_ms") or "nan") for r in shown_rows])
        recorded = "base_lag_ms" in shown_rows[0]
        extra = (
            {}
            if not recorded
            else {
                "none (no trajectory)": np.isnan(lag),
                "same sample (0 ms)": np.abs(lag) < 1.0,
                "1 sample older (20 ms)": np.abs(lag - 20.0) < 10.0,
                "2+ samples older": lag >= 30.0,
                "newer than the sample": lag <= -1.0,
            }
        )
        consumers.append(consumer_rows("twin_state", t, s, rr, age, stream, norm, window, extra))
    page = raw / "page_shown.json"
    if page.exists():
        frames = [f for f in json.loads(page.read_text()) if float(f["t_ms"]) >= cut]
        frames = [f for f in frames if f.get("shown") and f.get("raw")]
        if frames:
            t = np.array([float(f["t_ms"]) for f in frames])
            s = np.array([f["shown"] for f in frames], dtype=np.float64)
            rr = np.array([f["raw"] for f in frames], dtype=np.float64)
            # which sample the page's raw was: the newest recorded one with those angles
            key = {tuple(np.round(v, 2)): q for q, v in sorted(stream.v_by_seq.items())}
            seq = [key.get(tuple(np.round(v, 2)), -1) for v in rr]
            age = t - np.array([stream.t_by_seq.get(q, np.nan) for q in seq])
            consumers.append(consumer_rows("page", t, s, rr, age, stream, norm, window))
    for c in consumers:
        print_consumer(c)
    arm = [r for r in read(raw / "arm_commands.csv") if int(r["t_ns"]) / 1e6 >= cut]
    arm = [r for r in arm if r["source"] == "glove" and r.get("t_reach_ns") and r.get("aim_base")]
    if arm:
        from services.arm_commander.config import ArmConfig

        own = out / "run" / "arm_config.json"
        config = ArmConfig.load(own if own.exists() else None)
        rows_ = si.arm_rows(arm, {q: list(v) for q, v in stream.v_by_seq.items()}, config)
        age = rows_.t_reach_ms - np.array(
            [stream.t_by_seq.get(int(r["input_seq"] or -1), np.nan) for r in arm]
        )
        full = si.score_arm(rows_, stream.truth, config, take_window_ms=window)
        w = full["within_takes"]
        print(
            f"\narm_commander: all n={full['n']} aim/raw {full['shown_vs_raw']:.3f}; within takes "
            f"n={w['n']} aim/raw {w['shown_vs_raw']:.3f}; commanded/raw "
            f"{w['commanded']['mse'] / w['raw']['mse']:.3f}"
        )
        inside = ~stream.truth.after_take_start(rows_.t_reach_ms, window)
        print(f"  {'age of its sample at reach (ms)':<32}{'n':>6}{'raw MSE':>11}{'aim/raw':>11}")
        by_age = []
        for lo, hi in AGE_BUCKETS:
            m = inside & (age >= lo) & (age < hi)
            if m.sum() < 5:
                continue
            sub = si.ArmRows(
                rows_.t_reach_ms[m],
                rows_.aim[m],
                rows_.aim_raw[m],
                rows_.commanded[m],
                rows_.source,
            )
            got = si.score_arm(sub, stream.truth, config)
            if got["n"]:
                bucket, r_mse = f"{lo}-{hi}", got["raw"]["mse"]
                print(f"  {bucket:<32}{got['n']:>6}{r_mse:>11.6f}{got['shown_vs_raw']:>11.3f}")
                by_age.append(
                    {"age_ms": f"{lo}-{hi}", "n": got["n"], "aim_vs_raw": got["shown_vs_raw"]}
                )
        consumers.append(
            {"consumer": "arm_commander",
             "all": {"n": full["n"], "shown_vs_raw": full["shown_vs_raw"]},
             "within_takes": {"n": w["n"], "shown_vs_raw": w["shown_vs_raw"]}, "by_age": by_age}
        )  # fmt: skip
    result["consumers"] = consumers
    if args.json:
        args.json.write_text(json.dumps(result, indent=1, default=float))


if __name__ == "__main__":
    main()
