"""`greentwin arm …`: the arm's configuration and mapping table."""

from __future__ import annotations

from pathlib import Path

import typer

app = typer.Typer(
    help="Arm commander: per-arm config and the hand → arm mapping.", no_args_is_help=True
)


@app.command()
def config(path: Path | None = typer.Option(None, help="a per-arm JSON config to check")) -> None:
    """Print the (default or given) per-arm config as JSON: a starting point for a new arm."""
    from services.arm_commander.config import ArmConfig

    typer.echo(ArmConfig.load(path).model_dump_json(indent=2))


@app.command()
def mapping(path: Path | None = typer.Option(None, help="a per-arm JSON config")) -> None:
    """Print the mapping table (which input drives which joint) as Markdown."""
    from services.arm_commander.config import ArmConfig
    from services.arm_commander.docs import mapping_table

    typer.echo(mapping_table(ArmConfig.load(path)))


@app.command()
def estop(
    reset: bool = typer.Option(False, "--reset", help="release the latch instead of engaging it"),
    reason: str = typer.Option(..., help="why (a reset without one is refused by the arm)"),
    arm: str = typer.Option("arm1", help="arm id"),
    by: str = typer.Option("operator-console", help="who (recorded by the arm)"),
    user: str = typer.Option("operator", help="broker user allowed to write the e-stop"),
    password: str = typer.Option(
        ..., envvar="GREENTWIN_OPERATOR_PASSWORD", help="that user's password"
    ),
) -> None:
    """Engage (or --reset) an arm's emergency stop, as the broker user `operator`.

    The broker (GREENTWIN_MQTT_*) only lets operator, twin_state and admin write it.
    """
    import asyncio

    from shared.mqtt import Bus
    from shared.schemas import EStop, now_ns
    from shared.settings import BusSettings
    from shared.topics import ARM_ESTOP

    async def send() -> bool:
        async with Bus("arm-estop-cli", BusSettings(), username=user, password=password) as bus:
            await bus.wait_connected(10)
            msg = EStop(arm=arm, engaged=not reset, by=by, reason=reason, t_ns=now_ns())
            return await bus.publish(ARM_ESTOP, msg, arm=arm)

    try:
        ok = asyncio.run(send())
    except TimeoutError:
        ok = False
    typer.echo(f"e-stop {'reset' if reset else 'engaged'} for {arm}: {'sent' if ok else 'FAILED'}")
    raise typer.Exit(0 if ok else 1)
