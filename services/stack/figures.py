"""Figures 7, 8, 9 and 11 of the paper, from our run (matplotlib, written as PNG)."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from services.latency_probe.netmodel import PAPER_ONE_WAY_MS

GREEN = "#2a9d3a"


def _bars(
    path: Path,
    title: str,
    labels: list[str],
    stats: list[dict[str, float] | None],
    paper_total: float,
    paper_label: str,
) -> None:
    fig, ax = plt.subplots(figsize=(7, 4))
    x = np.arange(len(labels))
    means = [s["mean"] if s else 0.0 for s in stats]
    p99 = [max(s["p99"] - s["mean"], 0.0) if s else 0.0 for s in stats]
    ax.bar(
        x,
        means,
        yerr=[np.zeros(len(x)), p99],
        capsize=4,
        color="#4878a8",
        label="ours (mean, bar to p99)",
    )
    for i, s in enumerate(stats):
        ax.text(
            i,
            means[i],
            "not measured" if s is None else f"{s['mean']:.2f}",
            ha="center",
            va="bottom",
        )
    ours_total = sum(means)
    ax.axhline(paper_total, color="black", ls="--", label=f"{paper_label} {paper_total:.2f} ms")
    ax.axhline(
        ours_total, color=GREEN, ls=":", label=f"our total (sum of means) {ours_total:.2f} ms"
    )
    ax.set_xticks(x, labels)
    ax.set_ylabel("delay (ms)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def fig7(path: Path, summary: dict[str, Any]) -> None:
    st = summary["stages"]
    _bars(
        path,
        "Figure 7 — glove side: sensing and ingest (encode + publish)",
        ["sensing\n(glove→ingest)", "encoding\n(ingest)"],
        [st.get("sensing:glove_ingest"), st.get("encoding:glove_ingest")],
        summary["table1"]["paper"]["swg_total"],
        "paper SWG total",
    )


def fig8(path: Path, summary: dict[str, Any]) -> None:
    st = summary["stages"]
    _bars(
        path,
        "Figure 8 — digital twin side",
        ["prediction", "twin update", "render (3D page)"],
        [
            st.get("prediction:predictor"),
            st.get("twin_update:twin_state"),
            st.get("render:twin_page"),
        ],
        summary["table1"]["paper"]["dt_total"],
        "paper DT total",
    )


def fig9(path: Path, summary: dict[str, Any]) -> None:
    scen = summary["scenario"]
    ours = summary["network_one_way"]["ours"]
    fig, ax = plt.subplots(figsize=(6, 4))
    labels = ["edge (paper)", "cloud (paper)", f"{scen} (ours)"]
    vals = [PAPER_ONE_WAY_MS["edge"], PAPER_ONE_WAY_MS["cloud"], ours["mean"] if ours else 0.0]
    colors = ["#999999", "#999999", GREEN]
    ax.bar(labels, vals, color=colors)
    for i, v in enumerate(vals):
        ax.text(i, v, f"{v:.2f}" if (i < 2 or ours) else "not measured", ha="center", va="bottom")
    ax.set_ylabel("mean one-way latency (ms)")
    at = summary["network_one_way"]["measured_at"]
    ax.set_title(f"Figure 9 — network one-way latency, glove ingest → {at}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _rows(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def fig11(path: Path, raw: Path, summary: dict[str, Any]) -> None:
    """With a predictor: per prediction, its sample's one-way latency to the predictor and
    that minus the horizon it used. Without: the one-way latency to the probe."""
    rows = _rows(raw / "prediction_latency.csv") or _rows(raw / "latency.csv")
    fig, ax = plt.subplots(figsize=(9, 4))
    if rows:
        t0 = int(rows[0]["t_ns"])
        t = np.array([(int(r["t_ns"]) - t0) / 1e9 for r in rows])
        one = np.array([float(r["one_way_ms"]) for r in rows])
        ax.plot(t, one, color="black", lw=0.8, label="one-way latency, no prediction")
        eff = [
            (ti, float(r["effective_ms"]))
            for ti, r in zip(t, rows, strict=True)
            if r["effective_ms"]
        ]
        if eff:
            te, ve = zip(*eff, strict=True)
            ax.plot(te, ve, color=GREEN, lw=0.8, label="with prediction (one-way − horizon)")
        align = summary.get("alignment") or {}
        al = align.get("twin_shown") or align.get("predicted")
        if al:
            ax.axhline(
                al["lag_ms"],
                color=GREEN,
                ls="--",
                label=f"measured lag of the shown hand {al['lag_ms']:.0f} ms",
            )
        real = align.get("real_on_arrival")
        if real:
            ax.axhline(
                real["lag_ms"],
                color="black",
                ls="--",
                label=f"measured lag, real samples {real['lag_ms']:.0f} ms",
            )
    ax.axhline(0, color="#777777", lw=0.5)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("latency (ms)")
    ax.set_title(f"Figure 11 — {summary['scenario']} one-way latency over time")
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_all(out: Path, summary: dict[str, Any]) -> list[Path]:
    paths = [
        out / "fig7_glove_stages.png",
        out / "fig8_twin_stages.png",
        out / "fig9_network_one_way.png",
        out / "fig11_latency_over_time.png",
    ]
    fig7(paths[0], summary)
    fig8(paths[1], summary)
    fig9(paths[2], summary)
    fig11(paths[3], out / "raw", summary)
    return paths


def fig9_both(path: Path, edge: dict[str, Any], cloud: dict[str, Any]) -> None:
    """Figure 9 with both of our scenarios beside the paper's."""
    fig, ax = plt.subplots(figsize=(7, 4))
    labels, vals, colors = [], [], []
    for name, summ in (("edge", edge), ("cloud", cloud)):
        ours = summ["network_one_way"]["ours"]
        labels += [f"{name} (paper)", f"{name} (ours)"]
        vals += [PAPER_ONE_WAY_MS[name], ours["mean"] if ours else 0.0]
        colors += ["#999999", GREEN]
    ax.bar(labels, vals, color=colors)
    for i, v in enumerate(vals):
        ax.text(i, v, f"{v:.2f}", ha="center", va="bottom")
    ax.set_ylabel("mean one-way latency (ms)")
    ax.set_title("Figure 9 — network one-way latency, edge and cloud")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
