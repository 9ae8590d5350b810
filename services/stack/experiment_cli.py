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
        typer.Option(help="data folder or take; default ../shared/data/asl_dataglove/001"),
    ] = None,
    speed: Annotated[float, typer.Option(help="replay speed factor")] = 1.0,
    delay_model: Annotated[
        str | None,
        typer.Option(help="override the emulated link: fixed:MS, normal:M,SD, trace:PATH…"),
    ] = None,
    seed: Annotated[int, typer.Option(help="seed of the delay model")] = 0,
    predictor_model: Annotated[
        Path | None, typer.Option(help="model file for the predictor (default: its own)")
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
    from services.stack.plan import default_recording
    from services.stack.report import build

    folder = out or REPO_ROOT / "artifacts" / f"latency-{scenario}-{time.strftime('%Y%m%d-%H%M%S')}"
    cfg = ExperimentConfig(
        scenario=scenario,
        duration_s=duration,
        out=folder,
        recording=recording or default_recording(),
        speed=speed,
        delay_model=delay_model,
        seed=seed,
        predictor_model=predictor_model,
        browser=browser,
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
    for m in summary["missing"]:
        typer.echo(f"  missing: {m}")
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
