"""Greenhouse nodes (ESP32 LoRa): telemetry, actuator commands and alerts."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from shared.schemas._base import SCHEMA_VERSION, Ident, Message, Seq, TimestampNs

Pct = Annotated[float, Field(ge=0.0, le=100.0)]


class GreenhouseTelemetry(Message):
    """One report of a node; a node reports only the sensors it has."""

    v: Literal[1] = SCHEMA_VERSION
    node: Ident
    seq: Seq
    t_ns: TimestampNs
    temperature_c: Annotated[float, Field(ge=-40.0, le=85.0)] | None = None
    humidity_pct: Pct | None = None
    water_level_pct: Pct | None = None
    spectrum: dict[str, Annotated[float, Field(ge=0.0, le=1e6)]] | None = Field(
        default=None, max_length=16, description="spectrometer channel → counts"
    )
    led_pct: Pct | None = None
    fan_on: bool | None = None
    source: Literal["sensor", "synthetic"] | None = Field(
        default=None,
        description="where the values come from: a node's sensors, or a simulator "
        "(`synthetic`, never to be taken for measurements); absent from nodes that do not say",
    )


class GreenhouseCommand(Message):
    """An actuator command for a node (LEDs, fans)."""

    v: Literal[1] = SCHEMA_VERSION
    node: Ident
    t_ns: TimestampNs
    led_pct: Pct | None = None
    fan_on: bool | None = None
    by: Annotated[str, Field(min_length=1, max_length=64)]


class GreenhouseAlert(Message):
    v: Literal[1] = SCHEMA_VERSION
    node: Ident
    kind: Literal["water_low", "temperature_out_of_band", "sensor_silent", "humidity_out_of_band"]
    severity: Literal["info", "warning", "critical"]
    t_ns: TimestampNs
    message: Annotated[str, Field(max_length=256)] = ""
