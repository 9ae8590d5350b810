"""Layouts: the default one, a user's file, and files with mistakes refused clearly."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from shared.armmodel.guard import CollisionGuard
from shared.armmodel.scene import DEFAULT_SCENE, SceneError, load_scene, parse_scene

FIX = Path(__file__).resolve().parents[1] / "fixtures" / "physics"


def test_the_default_scene_has_the_greenhouse_around_the_arm() -> None:
    s = load_scene(None)
    kinds = {o.kind for o in s.objects}
    assert {"mount", "shelf", "tray"} <= kinds and s.floor_z < s.arm.pos[2]
    assert load_scene(DEFAULT_SCENE) == s
    # the arm's safe pose and straight-up pose are clear of it
    g = CollisionGuard(s)
    assert g.pose((0, 30, 60, 0, 0, 10)) is None and g.pose((0, 0, 0, 0, 0, 10)) is None


def test_a_users_file_is_loaded() -> None:
    s = load_scene(FIX / "scene_rack_in_reach.json")
    assert [o.name for o in s.objects] == ["pedestal", "seedling_rack.post", "seedling_rack.board"]


def test_a_file_with_mistakes_is_refused_with_every_mistake_named() -> None:
    with pytest.raises(SceneError) as err:
        load_scene(FIX / "scene_broken.json")
    text = str(err.value)
    assert text.startswith(f"scene {FIX / 'scene_broken.json'}: ")
    assert "objects.0 (shelf_a).size.1: Input should be greater than 0" in text
    assert (
        "objects.1 (tray_1).kind: Input should be 'shelf', 'tray', 'mount', 'wall' or 'other'"
        in text
    )
    assert "objects.1 (tray_1).pos.2: Field required" in text  # two numbers where three belong
    assert "objects.2 (tray_2).colour: Extra inputs are not permitted" in text
    assert len(err.value.problems) == 4


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("{", "(file): Invalid JSON"),
        ('{"name": "x"}', "floor_z: Field required"),
        (
            '{"name": "x", "floor_z": -1, "objects": [{"name": "a", "kind": "tray", '
            '"size": [1, 1, 1], "pos": [0, 0, -2]}, {"name": "a", "kind": "tray", '
            '"size": [1, 1, 1], "pos": [0, 0, -2]}]}',
            "object names must be unique, repeated: ['a']",
        ),
        ('{"name": "x", "floor_z": 0.5}', "the arm's mount (z=0.0) is not above the floor"),
        (
            '{"name": "x", "floor_z": -1, "objects": [{"name": "p", "kind": "other", '
            '"shape": "cylinder", "size": [0.1, 0.2, 1], "pos": [1, 1, 0]}]}',
            "a cylinder's size is [radius, radius, height]",
        ),
    ],
)
def test_each_kind_of_mistake_reads_clearly(text: str, says: str) -> None:
    with pytest.raises(SceneError, match=r"^scene mine\.json: ") as err:
        parse_scene(text, "mine.json")
    assert says in str(err.value)


def test_a_missing_file_and_a_name_the_arm_uses_are_refused(tmp_path: Path) -> None:
    with pytest.raises(SceneError, match="cannot read it"):
        load_scene(tmp_path / "nope.json")
    clash = parse_scene(
        '{"name": "x", "floor_z": -1, "objects": [{"name": "forearm", "kind": "other", '
        '"size": [0.1, 0.1, 0.1], "pos": [1, 1, 0]}]}'
    )
    with pytest.raises(SceneError, match=r"object names \['forearm'\] are the arm's own geoms"):
        CollisionGuard(clash)


@pytest.mark.parametrize(
    ("module", "env"),
    [
        ("services.arm_commander", "GREENTWIN_ARM_SCENE_FILE"),
        ("services.twin_state", "GREENTWIN_TWIN_SCENE_FILE"),
    ],
)
def test_a_service_given_a_broken_layout_stops_at_once_saying_why(module: str, env: str) -> None:
    broken = FIX / "scene_broken.json"
    args = [sys.executable, "-m", module] + (["--dev"] if module.endswith("twin_state") else [])
    r = subprocess.run(
        args, env={**os.environ, env: str(broken), "GREENTWIN_MQTT_PORT": "1"},
        capture_output=True, text=True, timeout=60, cwd=FIX.parents[2],
    )  # fmt: skip
    assert r.returncode == 2, r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert last.endswith(f"invalid configuration: scene {broken}: " + "; ".join(
        load_problems(broken)
    ))  # fmt: skip
    assert "Traceback" not in r.stderr


def load_problems(path: Path) -> list[str]:
    with pytest.raises(SceneError) as err:
        load_scene(path)
    return err.value.problems
