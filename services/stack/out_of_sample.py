"""Out-of-sample by default (issue 16): the experiment replays a person its model never saw.

The shipped `default.pt` saw all twenty people of the data set; `direct_people_001-015.pt`
(and the older `people_001-015.pt`) saw 001–015 (provenance inside each file). The
experiment's default model is `direct_people_001-015.pt` and its
default recording the first person of the data set the model did not see; a replayed person
among the model's people is said loudly, in the terminal and in the report.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from services.stack.broker import REPO_ROOT
from services.stack.plan import default_recording as any_recording
from shared.recordings import SignFilter, load_recordings

MODELS = REPO_ROOT / "services" / "predictor" / "models"
DEFAULT_MODEL = MODELS / "direct_people_001-015.pt"
DATA = REPO_ROOT.parent / "shared" / "data" / "asl_dataglove"


class ModelError(ValueError):
    """A model file that is missing or cannot be read."""


def model_info(path: Path) -> dict[str, Any]:
    """Path, kind and the people the model saw (from its provenance; None if it says none)."""
    from services.predictor.evaluate import people_seen
    from services.predictor.model import PredictorModel

    if not Path(path).is_file():
        raise ModelError(f"no such model file: {path}")
    try:
        model = PredictorModel.load(Path(path))
    except Exception as exc:  # a torch or format error: say which file
        raise ModelError(f"{path}: not a predictor model file ({exc})") from None
    seen = people_seen(model)
    return {"path": str(path), "kind": model.kind, "people_seen": seen or None}


def recording_people(path: Path, signs: SignFilter = "all") -> list[str]:
    """Whose takes a recording holds (a person's folder, a data folder or one take)."""
    return sorted({t.user for t in load_recordings([path], signs)})


def default_recording(seen: Sequence[str] | None, data: Path = DATA) -> Path:
    """The first person of the data set the model never saw; else any real recording."""
    if data.is_dir() and seen is not None:
        people = sorted(p for p in data.iterdir() if p.is_dir() and p.name.isdigit())
        for person in people:
            if person.name not in seen:
                return person
    return any_recording()


def verdict(seen: Sequence[str] | None, replayed: Sequence[str]) -> dict[str, Any]:
    """Whether the replayed people are among those the model saw, and the warning if so."""
    overlap = sorted(set(seen or ()) & set(replayed))
    warn: str | None = None
    if seen is None:
        warn = (
            "WARNING: the model's provenance names no people: whether it saw the replayed "
            f"person ({', '.join(replayed)}) is unknown"
        )
    elif overlap:
        warn = (
            f"WARNING: in-sample — the model saw the replayed people {', '.join(overlap)}: "
            "its prediction errors here are optimistic (replay a person it never saw, e.g. "
            "--model services/predictor/models/direct_people_001-015.pt with "
            "--recording ../shared/data/asl_dataglove/016)"
        )
    return {
        "people_seen": list(seen) if seen is not None else None,
        "replayed_people": list(replayed),
        "in_sample": bool(overlap),
        "warning": warn,
    }
