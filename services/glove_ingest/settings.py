"""glove_ingest's settings (`GREENTWIN_GLOVE_*`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field
from pydantic_settings import SettingsConfigDict

from services.glove_ingest.calibration import default_dir
from shared.settings import ServiceSettings

GloveId = Annotated[str, Field(pattern=r"^[A-Za-z0-9_.-]{1,64}$")]


class GloveSettings(ServiceSettings):
    """Where the glove's frames come from and how they are turned into samples."""

    model_config = SettingsConfigDict(env_prefix="GREENTWIN_GLOVE_", extra="ignore")

    mqtt_username: str | None = Field("glove_ingest", description="broker user name")
    source: Literal["serial", "replay", "synthetic"] = Field(
        "synthetic", description="serial (a glove), replay (a recording) or synthetic"
    )
    glove: GloveId = Field("glove1", description="glove id (topic level); with gloves>1, a prefix")
    # serial
    port: str = Field("/dev/rfcomm0", description="serial device of the glove (HC-08 or pty)")
    baud: Annotated[int, Field(ge=300, le=4_000_000)] = Field(115200, description="baud rate")
    reopen_base_s: Annotated[float, Field(gt=0, le=60)] = Field(
        0.2, description="serial reopen backoff: uniform(0, min(cap, base·1.5ⁿ))"
    )
    reopen_cap_s: Annotated[float, Field(gt=0, le=600)] = Field(
        5.0, description="serial reopen backoff ceiling"
    )
    clock_window: Annotated[int, Field(ge=1, le=100_000)] = Field(
        100, description="frames in the sliding minimum that maps glove time onto host time"
    )
    # calibration
    user: GloveId | None = Field(None, description="apply this user's calibration profile")
    calibration_dir: Path = Field(default_factory=default_dir, description="profiles, one a user")
    # replay and synthetic
    replay_path: Path | None = Field(None, description="a take CSV, a person's folder or data dir")
    replay_signs: Literal["all", "dynamic", "static"] = Field(
        "all", description="which takes of replay_path to replay (by the data set's sign index)"
    )
    speed: Annotated[float, Field(gt=0, le=1000)] = Field(1.0, description="replay speed factor")
    loop: bool = Field(True, description="start the recording over when it ends")
    gloves: Annotated[int, Field(ge=1, le=1000)] = Field(1, description="gloves replayed at once")
    rate_hz: Annotated[float, Field(gt=0, le=1000)] = Field(
        50.0, description="synthetic sample rate; replay's gap between takes is one period"
    )
