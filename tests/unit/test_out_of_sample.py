"""Out-of-sample by default: which people a model saw, and the person the experiment replays."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from services.stack.broker import REPO_ROOT
from services.stack.out_of_sample import (
    DEFAULT_MODEL,
    ModelError,
    default_recording,
    model_info,
    recording_people,
    verdict,
)

FIXTURE = REPO_ROOT / "tests" / "fixtures" / "asl_small"


def test_the_default_model_never_saw_people_016_to_020() -> None:
    info = model_info(DEFAULT_MODEL)
    assert info["people_seen"] == [f"{i:03d}" for i in range(1, 16)]
    shipped = model_info(DEFAULT_MODEL.parent / "default.pt")
    assert shipped["people_seen"] == [f"{i:03d}" for i in range(1, 21)]  # saw everyone
    with pytest.raises(ModelError, match="no such model file"):
        model_info(REPO_ROOT / "nope.pt")


def test_the_default_recording_is_a_person_the_model_never_saw(tmp_path: Path) -> None:
    for person in ("001", "002", "003"):
        shutil.copytree(FIXTURE / person, tmp_path / person)
    assert default_recording(["001", "002"], data=tmp_path) == tmp_path / "003"
    assert default_recording(["002"], data=tmp_path) == tmp_path / "001"
    # everyone seen (or no data set): any real recording, which verdict() then flags
    assert default_recording(["001", "002", "003"], data=tmp_path).is_dir()
    assert recording_people(tmp_path / "002") == ["002"]
    assert recording_people(tmp_path) == ["001", "002", "003"]
    assert recording_people(tmp_path / "001" / "hello_seg00.csv") == ["001"]


def test_replaying_a_seen_person_is_flagged() -> None:
    ok = verdict([f"{i:03d}" for i in range(1, 16)], ["016"])
    assert not ok["in_sample"] and ok["warning"] is None and ok["replayed_people"] == ["016"]
    bad = verdict([f"{i:03d}" for i in range(1, 21)], ["001"])
    assert bad["in_sample"] and bad["warning"].startswith("WARNING: in-sample")
    assert "001" in bad["warning"]
    unknown = verdict(None, ["016"])
    assert not unknown["in_sample"] and "names no people" in unknown["warning"]
