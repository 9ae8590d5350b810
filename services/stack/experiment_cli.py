"""`greentwin experiment latency --scenario edge|cloud`: the paper's latency experiment."""

from __future__ import annotations

import asyncio
import time
from pathlib import Path
from typing import Annotated, Literal

import typer

app = typer.Typer(help="Experiments of the paper, run on our system.", no_args_is_help=True)


@app.command()
def latency(
    scenario: Annotated[
        Literal["edge", "cloud"], typer.Option(help="the paper's edge or cloud deployment")
    ] = "edge",
    duration: Annotated[float, typer.Option(min=5.0, help="seconds of glove replay")] = 60.0,
    out: Annotated[
        Path | None,
        typer.Option(help="report folder (default artifacts/latency-<scenario>-<time>)"),
    ] = None,
    recording: Annotated[
        Path | None,
        typer.Option(
            help="data folder, person or take; default: the first person of "
            "../shared/data/asl_dataglove the model never saw"
        ),
    ] = None,
    signs: Annotated[
        Literal["dynamic", "static", "all"],
        typer.Option(help="which takes of the recording to replay (static ones hardly move)"),
    ] = "dynamic",
    speed: Annotated[float, typer.Option(help="replay speed factor")] = 1.0,
    delay_model: Annotated[
        str | None,
        typer.Option(help="override the emulated link: fixed:MS, normal:M,SD, trace:PATH…"),
    ] = None,
    seed: Annotated[int, typer.Option(help="seed of the delay model")] = 0,
    model: Annotated[
        Path | None,
        typer.Option(
            "--model",
            "--predictor-model",
            help="the predictor's model file (default services/predictor/models/"
            "direct_people_001-015.pt, which never saw people 016-020)",
        ),
    ] = None,
    browser: Annotated[
        bool,
        typer.Option(
            help="open the twin's 3D page in headless chromium to time its render "
            "(software WebGL on the same CPUs: it slows every other stage)"
        ),
    ] = False,
    warmup: Annotated[float, typer.Option(help="seconds left out at the start")] = 3.0,
) -> None:
    """Run glove replay → emulated link → broker → predictor, twin, probe; write the report."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    from services.stack.broker import REPO_ROOT, BrokerError
    from services.stack.experiment import ExperimentConfig, run_experiment
    from services.stack.out_of_sample import (
        DEFAULT_MODEL,
        ModelError,
        default_recording,
        model_info,
        recording_people,
        verdict,
    )
    from services.stack.report import build
    from shared.recordings import RecordingError

    def bad(message: str) -> typer.Exit:
        typer.echo(f"experiment latency: {message}", err=True)
        return typer.Exit(2)

    if speed <= 0:
        raise bad(f"--speed must be > 0, got {speed}")
    if not 0 <= warmup < duration:
        raise bad(f"--warmup must be at least 0 and shorter than --duration, got {warmup}")
    if delay_model is not None:
        from services.latency_probe.netmodel import parse_model

        try:
            parse_model(delay_model, seed)
        except (ValueError, OSError) as exc:
            raise bad(f"--delay-model {delay_model!r}: {exc}") from None
    model_path = model or DEFAULT_MODEL
    try:
        info_model = model_info(model_path)
    except ModelError as exc:
        raise bad(f"--model: {exc}") from None
    seen = info_model["people_seen"]
    rec = recording or default_recording(seen)
    if not rec.exists():
        raise bad(f"--recording: no such file or folder: {rec}")
    try:
        people = recording_people(rec, signs)
    except (OSError, RecordingError) as exc:
        raise bad(f"--recording {rec}: {exc}") from None
    if not people:
        raise bad(f"--recording {rec}: no takes ({signs} signs) to replay")
    oos = verdict(seen, people)
    typer.echo(
        f"model {model_path} saw {', '.join(seen) if seen else 'no people it names'}; "
        f"replaying {', '.join(people)} ({rec}, {signs} signs)"
    )
    if oos["warning"]:
        typer.secho(oos["warning"], err=True, fg="red", bold=True)

    folder = out or REPO_ROOT / "artifacts" / f"latency-{scenario}-{time.strftime('%Y%m%d-%H%M%S')}"
    cfg = ExperimentConfig(
        scenario=scenario,
        duration_s=duration,
        out=folder,
        recording=rec,
        speed=speed,
        delay_model=delay_model,
        seed=seed,
        predictor_model=model_path,
        browser=browser,
        signs=signs,
        provenance={"model": info_model, **oos},
    )
    with Progress(
        TextColumn(f"[bold]{scenario}[/bold]"),
        BarColumn(),
        TextColumn("{task.completed:.0f}/{task.total:.0f} s"),
        TextColumn("{task.description}"),
        TimeRemainingColumn(),
    ) as bar:
        task = bar.add_task("starting", total=duration)

        def progress(elapsed: float, what: str) -> None:
            bar.update(task, completed=elapsed, description=what)

        try:
            info = asyncio.run(run_experiment(cfg, progress))
        except BrokerError as exc:
            typer.echo(f"experiment: cannot start the broker: {exc}", err=True)
            raise typer.Exit(1) from None
    for name, s in info["services"].items():  # type: ignore[attr-defined]
        typer.echo(f"  {name:20} {s['status']}")
    summary = build(folder, warmup_s=warmup)
    t1 = summary["table1"]
    for key in ("swg_total", "network", "dt_total", "total"):
        ours = t1["ours"][key]
        mine = "       —" if ours is None else f"{ours:8.2f}"
        typer.echo(f"  {key:10} ours {mine} ms   paper {t1['paper'][key]:8.2f} ms")
    for c in summary["same_instant"]:
        if c.get("shown") is None:
            typer.echo(f"  same instant, {c['consumer']:13} {c.get('not_reported', 'no data')}")
            continue
        ratio = c.get("shown_vs_raw")
        typer.echo(
            f"  same instant, {c['consumer']:13} n {c['n']:5}  MSE shown {c['shown']['mse']:.6f}"
            f" raw {c['raw']['mse']:.6f}"
            + (f" (×{ratio:.2f})" if ratio is not None else "")
            + f"  RMSE {c['shown']['rmse_deg']:.2f}° / {c['raw']['rmse_deg']:.2f}°"
        )
    for m in summary["missing"]:
        typer.echo(f"  missing: {m}")
    for w in summary["warnings"]:
        typer.secho(w, err=True, fg="red", bold=True)
    typer.echo(f"report: {folder / 'report.md'}")


@app.command()
def combine(
    edge: Annotated[Path, typer.Option(help="report folder of an edge run")],
    cloud: Annotated[Path, typer.Option(help="report folder of a cloud run")],
    out: Annotated[Path, typer.Option(help="where table1.md and fig9 go")] = Path(
        "artifacts/latency-combined"
    ),
) -> None:
    """Table 1 with edge and cloud side by side, and Figure 9 with both."""
    from services.stack.report import combine as do_combine

    typer.echo(do_combine(edge, cloud, out))
    typer.echo(f"report: {out / 'table1.md'}")
