"""Settings of the predictor service (`GREENTWIN_PREDICTOR_*`)."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Annotated

from pydantic import Field, field_validator
from pydantic_settings import NoDecode, SettingsConfigDict

from shared.settings import ServiceSettings

DEFAULT_MODEL = Path(__file__).parent / "models" / "default.pt"


class PredictorSettings(ServiceSettings):
    model_config = SettingsConfigDict(env_prefix="GREENTWIN_PREDICTOR_", extra="ignore")

    model: Path = Field(DEFAULT_MODEL, description="the default model file")
    models_dir: Path | None = Field(
        None, description="folder of per-user models `<user>.pt` (GloveSample.user)"
    )
    horizon_ms: Annotated[float, Field(ge=0, le=2000)] | None = Field(
        None, description="fixed horizon; unset: from the latency probe's estimate"
    )
    link: str = Field(
        "edge",
        pattern=r"^[A-Za-z0-9_.-]{1,64}$",
        description="probe link whose estimate sets the horizon",
    )
    default_horizon_ms: Annotated[float, Field(ge=0, le=2000)] = Field(
        20.0, description="horizon until the first latency estimate arrives"
    )
    max_gloves: Annotated[int, Field(ge=1, le=100_000)] = Field(
        1024,
        description="gloves with a window at once; past it a new glove takes the place of one "
        "silent for 30 s, else its samples are refused (counted)",
    )
    sites: Annotated[list[str], NoDecode] = Field(
        default_factory=list,
        description="further greenhouses (sites) this process serves besides "
        "GREENTWIN_MQTT_SITE, comma-separated: one broker session and one state per site",
    )
    shard: str = Field("0/1", description="i/n: this process serves gloves with hash % n == i")
    restart_gap: Annotated[int, Field(ge=1)] = Field(
        500, description="a seq this far below the newest means the glove restarted"
    )
    flush_ms: Annotated[float, Field(gt=0, le=1000)] = Field(
        5.0, description="predict at the latest when the oldest pending sample is this old"
    )
    max_batch: Annotated[int, Field(ge=1, le=100_000)] = Field(
        256, description="predict at the latest when this many gloves are pending"
    )
    glove_norm: bool = Field(
        False,
        description="per-glove normalization: the learned candidates see each glove's angles "
        "mapped from its own range (calibration profile, else observed) into the model's "
        "training range (needs the model's glove_reference)",
    )
    online: bool = Field(False, description="online adaptation of the actor (DDPG updates)")
    online_buffer: Annotated[int, Field(ge=128, le=1_000_000)] = 20_000
    online_every: Annotated[int, Field(ge=1)] = Field(
        64, description="new transitions between two background update rounds"
    )
    online_guard: bool = Field(
        True,
        description="publish adapted weights only when they beat the live ones on held-out"
        " recent transitions",
    )

    @field_validator("sites", mode="before")
    @classmethod
    def _split_sites(cls, v: object) -> object:
        return [x.strip() for x in v.split(",") if x.strip()] if isinstance(v, str) else v

    @field_validator("sites")
    @classmethod
    def _check_sites(cls, v: list[str]) -> list[str]:
        for site in v:
            if not re.fullmatch(r"[A-Za-z0-9_.-]{1,64}", site):
                raise ValueError(f"{site!r} is not a valid site id")
        return v

    @field_validator("shard")
    @classmethod
    def _check_shard(cls, v: str) -> str:
        parse_shard(v)
        return v

    def shard_pair(self) -> tuple[int, int]:
        return parse_shard(self.shard)


def parse_shard(text: str) -> tuple[int, int]:
    try:
        i_s, n_s = text.split("/")
        i, n = int(i_s), int(n_s)
    except ValueError:
        raise ValueError(f"shard must be i/n, got {text!r}") from None
    if n < 1 or not 0 <= i < n:
        raise ValueError(f"shard needs 0 <= i < n, got {text!r}")
    return i, n
