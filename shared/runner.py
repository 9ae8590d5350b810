"""The one way a service process starts: its flags, logging, the bus, its loops.

`python -m services.<name>` is a `service_app(...)`: a typer command whose flags are the
service's settings (`--replay_path` or `--replay-path` for `GREENTWIN_GLOVE_REPLAY_PATH`; a
flag wins over the environment; secrets are environment only). An invalid setting exits with
status 2, naming the variable. The service's start function then calls `run_service`, which
owns the broker connection (`async with bus`, for the whole process) and hands it to the
service's body. A refused login exits with status 2 and a clear message instead of retrying.
"""

from __future__ import annotations

import asyncio
import gc
import inspect
import logging
import signal
import sys
import types
import typing
from collections.abc import Callable, Coroutine, Mapping
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer
from prometheus_client import start_http_server
from pydantic import SecretStr, ValidationError

from shared.errors import AuthRefused
from shared.logs import event, setup_logging
from shared.mqtt import Bus
from shared.settings import BusSettings, ServiceSettings

log = logging.getLogger("greentwin.runner")
Body = Callable[[Bus], Coroutine[Any, Any, None]]
S = TypeVar("S", bound=ServiceSettings)
_SCALARS = (str, int, float, bool, Path)


def cancel_on_signals(task: asyncio.Task[Any] | None = None) -> None:
    """SIGINT and SIGTERM cancel `task` (the current one): a clean stop even when the process
    was started with SIGINT ignored (a background job of a non-interactive shell)."""
    task = task or asyncio.current_task()
    if task is None:
        return
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, task.cancel)


def make_bus(service: str, bus: BusSettings, settings: ServiceSettings, version: str = "") -> Bus:
    return Bus(
        service,
        bus,
        username=settings.mqtt_username,
        password=settings.mqtt_password.get_secret_value() if settings.mqtt_password else None,
        client_id=settings.client_id,
        instance=settings.instance,
        version=version,
    )


# Seconds after the first connect at which the heap is frozen (see `_freeze_heap`).
FREEZE_AFTER_S = (2.0, 10.0, 30.0)


async def serve(bus: Bus, body: Body) -> None:
    """Run the service's body inside the bus session until either ends."""
    async with bus:
        freezer = asyncio.create_task(_freeze_heap(bus), name="gc.freeze")
        try:
            await body(bus)
        finally:
            freezer.cancel()


async def _freeze_heap(bus: Bus) -> None:
    """Move what start-up allocated (torch, FastAPI, models: a quarter of a million objects)
    out of the garbage collector's view (`gc.freeze`). A full collection otherwise walks all
    of them, 100+ ms during which the service reads nothing: the p99 of every service under
    load. Done a few times in the first half minute, as bodies load their parts lazily."""
    await bus.connected.wait()
    waited = 0.0
    for i, at in enumerate(FREEZE_AFTER_S):
        await asyncio.sleep(at - waited)
        waited = at
        if i == 0:
            gc.collect()  # once, early: later ones would be the very pause this avoids
        gc.freeze()
        event(log, logging.DEBUG, "heap_frozen", objects=gc.get_freeze_count())


def run_service(
    service: str, settings: ServiceSettings, body: Body, bus_settings: BusSettings | None = None
) -> int:
    """Entry point for `__main__`: returns the process exit status."""
    setup_logging(service, settings.log_level, settings.log_format)
    bus = make_bus(service, bus_settings or BusSettings(), settings)
    if settings.metrics_port:
        start_http_server(settings.metrics_port, addr=settings.metrics_host)
        event(log, logging.INFO, "metrics_listening", port=settings.metrics_port)

    async def main() -> None:
        cancel_on_signals()
        try:
            await serve(bus, body)
        except asyncio.CancelledError:
            event(log, logging.INFO, "stopped", service=service)

    refused: list[BaseException] = []
    try:
        asyncio.run(main())
    except* AuthRefused as group:
        refused.extend(group.exceptions)
    if refused:
        prefix = str(settings.model_config.get("env_prefix", "GREENTWIN_*_"))
        print(f"{service}: {refused[0]} (check {prefix}MQTT_USERNAME/PASSWORD)", file=sys.stderr)
        return 2
    return 0


def invalid_settings(service: str, prefix: str, exc: ValidationError) -> str:
    """One line per invalid setting, each naming its environment variable."""
    lines = []
    for err in exc.errors():
        field = ".".join(str(p) for p in err.get("loc", ()))
        where = f"{prefix}{field.upper()} (--{field}): " if field else ""
        lines.append(f"{service}: invalid configuration: {where}{err.get('msg', '')}")
    return "\n".join(lines)


def load_settings(service: str, cls: type[S], **overrides: Any) -> S:
    """The service's settings from the environment and `overrides`; exit 2 if invalid."""
    try:
        return cls(**overrides)
    except ValidationError as exc:
        prefix = str(cls.model_config.get("env_prefix", ""))
        print(invalid_settings(service, prefix, exc), file=sys.stderr)
        raise SystemExit(2) from None


def _flag_type(annotation: Any) -> type | None:
    """The scalar a field's flag takes, or None when it is set by environment only (secrets,
    JSON lists and objects)."""
    args = [a for a in typing.get_args(annotation) if a is not type(None)]
    origin = typing.get_origin(annotation)
    if origin is Annotated:
        return _flag_type(args[0])
    if origin in (typing.Union, types.UnionType):
        return _flag_type(args[0]) if len(args) == 1 else None
    if origin is typing.Literal:
        return str
    if annotation is SecretStr:
        return None
    return annotation if annotation in _SCALARS else None


def service_app(
    service: str,
    cls: type[S],
    start: Callable[[S], int],
    *,
    aliases: Mapping[str, str] | None = None,
) -> typer.Typer:
    """`python -m services.<name>`: one flag per scalar setting (`aliases` adds short names,
    e.g. `--port` for `http_port`), then `start(settings)`, whose result is the exit status."""
    prefix = str(cls.model_config.get("env_prefix", ""))
    extra: dict[str, list[str]] = {}
    for flag, field in (aliases or {}).items():
        extra.setdefault(field, []).append(flag)
    params = []
    for name, info in cls.model_fields.items():
        kind = _flag_type(info.annotation)
        if kind is None:
            continue
        names = [f"--{name}", *([f"--{name.replace('_', '-')}"] if "_" in name else [])]
        names += extra.get(name, [])
        help_ = f"{info.description or ''} (env {prefix}{name.upper()})".strip()
        if kind is bool:
            names = [f"{n}/--no-{n[2:]}" for n in names]
        option = typer.Option(*names, help=help_, show_default=False)
        params.append(
            inspect.Parameter(
                name,
                inspect.Parameter.KEYWORD_ONLY,
                default=None,
                annotation=Annotated[kind | None, option],
            )
        )

    def main(**flags: Any) -> None:
        settings = load_settings(service, cls, **{k: v for k, v in flags.items() if v is not None})
        raise SystemExit(start(settings))

    main.__signature__ = inspect.Signature(params)  # type: ignore[attr-defined]
    main.__annotations__ = {p.name: p.annotation for p in params}
    main.__doc__ = f"The {service} service (settings: {prefix}*, flags override them)."
    app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
    app.command(name=service)(main)
    return app
