"""`greentwin predictor train|evaluate` (torch and SB3 are imported inside the commands)."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer

app = typer.Typer(help="Hand-motion predictor: train and evaluate.", no_args_is_help=True)

PathsOpt = Annotated[list[Path], typer.Option(help="data folder, person folder or CSV; repeat")]


def _csv_ints(text: str) -> list[int]:
    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise typer.BadParameter(f"expected integers separated by commas, got {text!r}") from None


@app.command()
def evaluate(
    train: Annotated[
        list[Path] | None, typer.Option(help="people to fit on: data, person folder or CSV; repeat")
    ] = None,
    test: Annotated[list[Path] | None, typer.Option(help="held-out data; repeat")] = None,
    signs: Annotated[str, typer.Option(help="dynamic, static or all")] = "dynamic",
    horizons: Annotated[str, typer.Option(help="ms, comma-separated")] = "20,40,60,80,100",
    predictors: Annotated[
        str | None,
        typer.Option(
            help="comma-separated names (default: hold,constant_velocity,kalman,linear,mlp,"
            "ddpg,served; with --model alone: hold,constant_velocity,model,served)"
        ),
    ] = None,
    model: Annotated[
        Path | None, typer.Option(help="score this saved model file (no --train needed)")
    ] = None,
    steps: Annotated[int, typer.Option(help="DDPG training steps")] = 50_000,
    cv: Annotated[int, typer.Option(help="leave-people-out folds over --train (0 = off)")] = 0,
    keep_spins: Annotated[bool, typer.Option(help="keep takes whose roll spins > 180°")] = False,
    seed: int = 0,
    json_out: Annotated[Path | None, typer.Option("--json", help="write the results here")] = None,
    save_models: Annotated[
        Path | None, typer.Option(help="folder to save the trained DDPG models in (not --cv)")
    ] = None,
) -> None:
    """Score predictors on held-out people; prints the Table 2 layout per horizon."""
    import torch

    from services.predictor.evaluate import evaluate as run_eval
    from services.predictor.evaluate import table2

    torch.set_num_threads(1)
    if signs not in ("dynamic", "static", "all"):
        raise typer.BadParameter("--signs must be dynamic, static or all")
    if not cv and not test:
        raise typer.BadParameter("give --test, or --cv N for leave-people-out")
    if not train and model is None:
        raise typer.BadParameter("give --train people to fit on, or --model FILE to score")
    try:
        report = run_eval(
            train or [],
            test or [],
            signs=signs,  # type: ignore[arg-type]
            horizons_ms=_csv_ints(horizons),
            predictors=[p.strip() for p in predictors.split(",") if p.strip()]
            if predictors
            else None,
            steps=steps,
            cv=cv,
            keep_spins=keep_spins,
            seed=seed,
            say=lambda s: typer.echo(s, err=True),
            save_models=save_models,
            model_path=model,
        )
    except (ValueError, FileNotFoundError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    typer.echo(table2(report))
    if json_out:
        json_out.parent.mkdir(parents=True, exist_ok=True)
        json_out.write_text(json.dumps(report, indent=1))
        typer.echo(f"wrote {json_out}", err=True)


@app.command()
def train(
    data: PathsOpt,
    out: Annotated[Path, typer.Option(help="model file to write (.pt)")],
    kind: Annotated[
        str, typer.Option(help="ddpg (improved), ddpg_paper, or direct (supervised, every horizon)")
    ] = "ddpg",
    signs: Annotated[str, typer.Option(help="dynamic, static or all")] = "all",
    val_signs: Annotated[
        str | None, typer.Option(help="direct: the validation people's signs (default: --signs)")
    ] = None,
    horizons: Annotated[str, typer.Option(help="ms, comma-separated")] = "20,40,60,80,100",
    steps: Annotated[int, typer.Option(help="DDPG training steps")] = 50_000,
    epochs: Annotated[int, typer.Option(help="direct: most epochs (early stopping)")] = 30,
    nets: Annotated[int, typer.Option(help="direct: networks in the ensemble")] = 1,
    member_signs: Annotated[
        str, typer.Option(help="direct: each member's windows in turn, e.g. all,dynamic")
    ] = "all",
    hidden: Annotated[str, typer.Option(help="direct: hidden layer sizes")] = "256,128",
    base: Annotated[str, typer.Option(help="direct: ridge or hold, what it corrects")] = "ridge",
    keep_spins: bool = False,
    seed: int = 0,
) -> None:
    """Train a predictor and write its model file (normalization, window, horizons…): the
    DDPG forms, or the supervised `direct` network onto every horizon at once."""
    import torch

    from services.predictor.train import train_model

    torch.set_num_threads(1)
    if kind not in ("ddpg", "ddpg_paper", "direct"):
        raise typer.BadParameter("--kind must be ddpg, ddpg_paper or direct")
    for name, value in (("--signs", signs), ("--val-signs", val_signs or signs)):
        if value not in ("dynamic", "static", "all"):
            raise typer.BadParameter(f"{name} must be dynamic, static or all")
    members = tuple(m.strip() for m in member_signs.split(",") if m.strip())
    if not members or any(m not in ("all", "dynamic") for m in members):
        raise typer.BadParameter("--member-signs: all or dynamic, comma-separated")
    if base not in ("ridge", "hold"):
        raise typer.BadParameter("--base must be ridge or hold")
    direct = None
    if kind == "direct":
        from services.predictor.direct import DirectConfig

        direct = DirectConfig(
            hidden=tuple(_csv_ints(hidden)),
            epochs=epochs,
            nets=nets,
            member_signs=members,
            base=base,
            seed=seed,
        )
    try:
        model = train_model(
            data,
            kind=kind,  # type: ignore[arg-type]
            signs=signs,  # type: ignore[arg-type]
            horizons_ms=_csv_ints(horizons),
            steps=steps,
            keep_spins=keep_spins,
            seed=seed,
            say=lambda s: typer.echo(s, err=True),
            direct=direct,
            val_signs=val_signs,  # type: ignore[arg-type]
        )
    except (ValueError, FileNotFoundError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    model.provenance.setdefault("command", "greentwin " + " ".join(sys.argv[1:]))
    model.save(out)
    typer.echo(f"wrote {out} ({out.stat().st_size // 1024} KiB)")


@app.command()
def reference(
    model: Annotated[Path, typer.Option(help="model file to add the glove reference to")],
    data: PathsOpt,
    out: Annotated[Path | None, typer.Option(help="write here (default: the model file)")] = None,
) -> None:
    """Add the training people's range (per-glove normalization's reference) to a model file
    made before it: computed on the people it was fitted on (its provenance), found under
    --data, with its sign filter."""
    from services.predictor.data import load_takes
    from services.predictor.glove_norm import reference_for
    from services.predictor.model import PredictorModel

    m = PredictorModel.load(model)
    prov = m.provenance
    people = [str(u) for u in prov.get("fit_users") or prov.get("users") or []]
    signs = str(prov.get("sign_filter") or prov.get("signs") or "all")
    if signs not in ("dynamic", "static", "all") or not people:
        typer.echo(f"error: {model} names no fit people or sign filter in its provenance", err=True)
        raise typer.Exit(2)
    ts = load_takes(data, signs)  # type: ignore[arg-type]
    missing = sorted(set(people) - set(ts.users))
    if missing:
        typer.echo(f"error: people {missing} of {model} are not under the data given", err=True)
        raise typer.Exit(2)
    ref = reference_for(ts, people)
    m.provenance["glove_reference"] = {**ref.to_dict(), "people": people, "signs": signs}
    target = out or model
    m.save(target)
    lo = ", ".join(f"{v:.1f}" for v in ref.lo)
    hi = ", ".join(f"{v:.1f}" for v in ref.hi)
    typer.echo(f"wrote {target}: glove reference of {len(people)} people ({signs} signs), "
               f"q{100 * ref.q[0]:.0f} [{lo}], q{100 * ref.q[1]:.0f} [{hi}]")  # fmt: skip


@app.command()
def synthetic(
    out: Annotated[Path, typer.Option(help="folder to write the synthetic takes in")],
    people: int = 5,
    takes: int = 20,
    samples: int = 250,
    noise_deg: float = 0.05,
    seed: int = 0,
) -> None:
    """Write synthetic smooth hand motion (not a recording: a generalization test)."""
    from services.predictor.synthetic import generate

    files = generate(
        out, people=people, takes=takes, samples=samples, noise_deg=noise_deg, seed=seed
    )
    typer.echo(f"wrote {len(files)} synthetic takes under {out}")
