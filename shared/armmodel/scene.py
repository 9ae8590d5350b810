"""The greenhouse around the arm: a layout file, validated, with errors a person can act on.

A layout is JSON (docs/physics.md has the format): where the arm's mount stands, the floor,
a clearance, and named boxes and cylinders (shelves, trays, the mount, anything else). The
repo's default is `scene_default.json`; a user's own file is named by
`GREENTWIN_ARM_SCENE_FILE` / `GREENTWIN_TWIN_SCENE_FILE` (give both services the same file).
"""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path
from typing import Annotated, Literal, Self

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from shared.errors import GreentwinError

DEFAULT_SCENE = Path(__file__).with_name("scene_default.json")

Metres = Annotated[float, Field(ge=-20.0, le=20.0)]
Size = Annotated[float, Field(gt=0.0, le=20.0)]
Name = Annotated[str, Field(pattern=r"^[A-Za-z0-9_.-]{1,48}$")]
Vec3 = tuple[Metres, Metres, Metres]


class SceneError(GreentwinError, ValueError):
    """A layout file that cannot be used; `problems` has one line per fault."""

    def __init__(self, source: str, problems: list[str]) -> None:
        super().__init__(f"scene {source}: " + "; ".join(problems))
        self.source = source
        self.problems = problems


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, strict=True)


class Mount(_Strict):
    """Where the arm's frame (the centre of its plinth's foot) stands, and its heading."""

    pos: Vec3 = (0.0, 0.0, 0.0)
    yaw_deg: Annotated[float, Field(ge=-180.0, le=180.0)] = 0.0


class Obstacle(_Strict):
    """One solid: a box (`size` = full x, y, z lengths) or an upright cylinder
    (`size` = radius, radius, height), centred at `pos`, turned `yaw_deg` about z."""

    name: Name
    kind: Literal["shelf", "tray", "mount", "wall", "other"]
    shape: Literal["box", "cylinder"] = "box"
    size: tuple[Size, Size, Size]
    pos: Vec3
    yaw_deg: Annotated[float, Field(ge=-180.0, le=180.0)] = 0.0
    rgba: tuple[float, float, float, float] | None = None

    @model_validator(mode="after")
    def _round(self) -> Self:
        if self.shape == "cylinder" and self.size[0] != self.size[1]:
            raise ValueError("a cylinder's size is [radius, radius, height]")
        return self


class Scene(_Strict):
    v: Literal[1] = 1
    name: Annotated[str, Field(min_length=1, max_length=80)]
    clearance_m: Annotated[float, Field(ge=0.0, le=0.1)] = Field(
        0.01, description="the guard refuses poses closer than this to any obstacle"
    )
    floor_z: Metres = Field(description="height of the floor (a plane), metres")
    arm: Mount = Mount()
    objects: Annotated[list[Obstacle], Field(max_length=500)] = []

    @model_validator(mode="after")
    def _consistent(self) -> Self:
        names = [o.name for o in self.objects]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"object names must be unique, repeated: {dup}")
        if "floor" in names:
            raise ValueError('"floor" is the plane at floor_z; name the object otherwise')
        if self.arm.pos[2] <= self.floor_z:
            raise ValueError(f"the arm's mount (z={self.arm.pos[2]}) is not above the floor")
        return self


def _names(text: str) -> dict[int, str]:
    """Object index → its name where the file gives one, to point at objects by name."""
    try:
        objects = json.loads(text).get("objects", [])
        return {i: o["name"] for i, o in enumerate(objects) if isinstance(o.get("name"), str)}
    except (ValueError, AttributeError, TypeError):
        return {}


def _problems(err: ValidationError, text: str) -> list[str]:
    names, out = _names(text), []
    for e in err.errors():
        parts = [str(p) for p in e["loc"]]
        if len(parts) > 1 and parts[0] == "objects" and int(parts[1]) in names:
            parts[1] = f"{parts[1]} ({names[int(parts[1])]})"
        out.append(f"{'.'.join(parts) or '(file)'}: {e['msg']}")
    return out


def parse_scene(text: str, source: str = "<text>") -> Scene:
    try:
        return Scene.model_validate_json(text)
    except ValidationError as err:
        raise SceneError(source, _problems(err, text)) from None


def load_scene(path: Path | None = None) -> Scene:
    """The layout in `path`, or the repo's default when None."""
    if path is None:
        return default_scene()
    try:
        text = Path(path).read_text()
    except OSError as err:
        raise SceneError(str(path), [f"cannot read it: {err.strerror or err}"]) from None
    return parse_scene(text, str(path))


@cache
def default_scene() -> Scene:
    return parse_scene(DEFAULT_SCENE.read_text(), str(DEFAULT_SCENE))
