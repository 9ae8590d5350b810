"""`greentwin probe …`: the network emulator as a standalone relay."""

from __future__ import annotations

import asyncio
import contextlib
from typing import Annotated

import typer

app = typer.Typer(help="Latency probe tools: the network emulator.", no_args_is_help=True)


@app.command()
def emulate(
    upstream_port: Annotated[int, typer.Option(help="the broker's port")],
    upstream_host: Annotated[str, typer.Option(help="the broker's host")] = "127.0.0.1",
    listen_port: Annotated[int, typer.Option(help="where clients connect (0 = any)")] = 0,
    listen_host: Annotated[str, typer.Option()] = "127.0.0.1",
    up: Annotated[
        str,
        typer.Option(
            help="client→broker delay: edge, cloud, fixed:MS, normal:MEAN,SD, "
            "spikes:MEAN,SD,P,SPIKE_MS, trace:PATH"
        ),
    ] = "edge",
    down: Annotated[str | None, typer.Option(help="broker→client delay (default: as up)")] = None,
    seed: Annotated[int | None, typer.Option(help="random seed of the delay models")] = None,
) -> None:
    """Relay TCP from LISTEN to UPSTREAM, delaying each direction (until Ctrl-C)."""
    from services.latency_probe.emulator import Relay
    from services.latency_probe.netmodel import parse_model
    from shared.runner import cancel_on_signals

    try:
        up_model = parse_model(up, seed)
        down_model = parse_model(down or up, None if seed is None else seed + 100)
    except ValueError as exc:
        raise typer.BadParameter(str(exc)) from None

    async def main() -> None:
        cancel_on_signals()
        relay = Relay(
            upstream_host,
            upstream_port,
            up=up_model,
            down=down_model,
            listen_host=listen_host,
            listen_port=listen_port,
        )
        port = await relay.start()
        typer.echo(
            f"relaying {listen_host}:{port} → {upstream_host}:{upstream_port} "
            f"(up mean {up_model.mean_ms:.2f} ms, down mean {down_model.mean_ms:.2f} ms)"
        )
        try:
            await relay.serve_forever()
        except asyncio.CancelledError:
            pass  # Ctrl-C or SIGTERM: a clean stop
        finally:
            await relay.stop()

    with contextlib.suppress(KeyboardInterrupt):
        asyncio.run(main())
