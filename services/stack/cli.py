"""The `greentwin` command: `up`, `docs`, `version`, and one sub-command group per service
(each from that service's `cli.py`) plus the experiments (`experiment_cli.py`)."""

from __future__ import annotations

import asyncio
import contextlib
import importlib
import sys
from pathlib import Path
from typing import Annotated, Literal

import typer

from services.stack import docgen

app = typer.Typer(
    name="greentwin",
    help="Digital twin of a glove-controlled robotic arm in a hydroponic greenhouse.",
    no_args_is_help=True,
    add_completion=False,
)


@app.command()
def docs(
    check: Annotated[bool, typer.Option(help="only report stale files; exit 1 if any")] = False,
) -> None:
    """Regenerate docs/topics.md, docs/schemas/*.json, docs/configuration.md,
    mosquitto/acl and nats/authorization.conf.in from the models, the topic catalogue and the
    settings."""
    if check:
        stale = docgen.stale()
        for path in stale:
            typer.echo(f"stale: {path}")
        raise typer.Exit(1 if stale else 0)
    for path in docgen.write():
        typer.echo(f"wrote {path}")


@app.command("nats-auth")
def nats_auth(
    out: Annotated[Path, typer.Argument(help="the file to write (mode 0600)")],
) -> None:
    """Write a NATS node's authorization.conf (nats/node.conf.in includes it): every broker
    user with its catalogue permissions and its password from GREENTWIN_MQTT_PASSWORD_<USER>
    (as mosquitto/make-passwd.sh), plus GREENTWIN_MQTT_EXTRA_USERS "name:password …"
    (gloves, nodes: their own topics only)."""
    import os
    import re

    from shared.users import USERS

    passwords: dict[str, str | None] = {}
    missing = []
    for user in USERS:
        var = docgen.nats_password_variable(user)
        passwords[user] = os.environ.get(var) or None
        if passwords[user] is None:
            missing.append(var)
    if missing:
        typer.echo(f"nats-auth: set {' '.join(missing)}", err=True)
        raise typer.Exit(2)
    for pair in os.environ.get("GREENTWIN_MQTT_EXTRA_USERS", "").split():
        name, _, password = pair.partition(":")
        if not re.fullmatch(r"[A-Za-z0-9_-]{1,64}", name) or not password:
            typer.echo(f"nats-auth: bad extra user {name!r} (name:password)", err=True)
            raise typer.Exit(2)
        passwords[name] = password
    tmp = out.with_name(out.name + ".tmp")
    tmp.touch(mode=0o600)
    tmp.chmod(0o600)
    tmp.write_text(docgen.nats_authorization(passwords))
    tmp.replace(out)
    typer.echo(f"nats-auth: wrote {out} ({len(passwords)} users)")


@app.command()
def version() -> None:
    """Print the installed version."""
    from importlib.metadata import version as v

    typer.echo(v("greentwin"))


@app.command("up")
def up_command(
    duration: Annotated[float | None, typer.Option(help="stop after this many seconds")] = None,
    recording: Annotated[
        Path | None,
        typer.Option(help="a take CSV, person folder or data dir to replay (default: a real one)"),
    ] = None,
    site: Annotated[str, typer.Option(help="greenhouse id (second topic level)")] = "gh1",
    nodered: Annotated[bool, typer.Option(help="start Node-RED when it is installed")] = True,
    greenhouse: Annotated[bool, typer.Option(help="start the greenhouse simulator")] = True,
    ready_timeout: Annotated[float, typer.Option(help="seconds to wait for every service")] = 120.0,
    broker: Annotated[
        Literal["auto", "mosquitto", "embedded"],
        typer.Option(
            help="mosquitto, embedded (amqtt, MQTT 3.1.1, no users or ACLs) or auto "
            "(Mosquitto when installed)"
        ),
    ] = "auto",
    twin_port: Annotated[int, typer.Option(help="the twin's page and REST API")] = 8080,
    broker_port: Annotated[int, typer.Option(help="the MQTT broker")] = 1883,
    probe_port: Annotated[int, typer.Option(help="the latency probe's /metrics")] = 9105,
    nodered_port: Annotated[int, typer.Option(help="Node-RED's dashboard and editor")] = 1880,
    allow_other_ports: Annotated[
        bool,
        typer.Option(
            "--allow-other-ports",
            help="take any free port where a chosen one is busy (said when it happens); "
            "without it a busy port is refused before anything starts",
        ),
    ] = False,
) -> None:
    """Start the broker, the five services, the greenhouse and Node-RED on this machine.

    Checks its inputs and ports first; one stack per checkout (.greentwin/run/up.lock)."""
    from services.stack.up import UpOptions, up

    def say(line: str) -> None:
        print(line, flush=True)

    result: list[int] = []

    async def main() -> None:
        from shared.runner import cancel_on_signals

        cancel_on_signals()
        result.append(
            await up(
                UpOptions(
                    duration_s=duration,
                    recording=recording,
                    site=site,
                    nodered=nodered,
                    greenhouse=greenhouse,
                    ready_timeout_s=ready_timeout,
                    broker_kind=broker,
                    twin_port=twin_port,
                    broker_port=broker_port,
                    probe_port=probe_port,
                    nodered_port=nodered_port,
                    allow_other_ports=allow_other_ports,
                ),
                say,
            )
        )

    with contextlib.suppress(KeyboardInterrupt, asyncio.CancelledError):
        asyncio.run(main())
    sys.exit(result[0] if result else 0)


# Each service contributes one sub-command group from its `cli.py`, whose module-level
# imports stay light (torch and friends are imported inside the commands).
GROUPS: dict[str, str] = {
    "glove": "services.glove_ingest.cli",
    "predictor": "services.predictor.cli",
    "arm": "services.arm_commander.cli",
    "twin": "services.twin_state.cli",
    "probe": "services.latency_probe.cli",
    "experiment": "services.stack.experiment_cli",
}
for _name, _module in GROUPS.items():
    try:
        _mod = importlib.import_module(_module)
    except ModuleNotFoundError as _exc:
        if _exc.name is None or not _module.startswith(_exc.name):
            raise  # a real missing dependency inside the module, not an absent group
        continue
    app.add_typer(_mod.app, name=_name)


if __name__ == "__main__":
    app()
