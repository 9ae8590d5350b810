"""The collision guard: poses, paths, and real takes replayed through the commander."""

from __future__ import annotations

from pathlib import Path

from services.arm_commander.commander import Commander
from services.arm_commander.config import DEFAULT
from services.arm_commander.safety import Motion
from shared.armmodel.guard import CollisionGuard
from shared.armmodel.scene import default_scene, load_scene
from shared.recordings import read_take
from shared.schemas import ArmJoints, ArmTarget, now_ns
from tests.physics.replay import RecordingHardware, replay

FIX = Path(__file__).resolve().parents[1] / "fixtures"
HELLO = FIX / "asl_small" / "001" / "hello_seg00.csv"
RACK = FIX / "physics" / "scene_rack_in_reach.json"


def test_a_pose_in_a_tray_names_the_link_and_the_tray() -> None:
    g = CollisionGuard(default_scene())
    hit = g.pose((0, 90, 70, 0, 0, 10))  # leaning out over tray_1, reaching down into it
    assert hit is not None and hit.obstacle == "tray_1" and hit.link.startswith("jaw")
    assert hit.reason.startswith(f"collision: {hit.link} would hit tray_1 (")


def test_a_path_through_an_obstacle_is_refused_though_both_ends_are_clear() -> None:
    g = CollisionGuard(load_scene(RACK))
    a, b = (30, 60, 42, 0, 0, 34), (-40, 60, 42, 0, 0, 34)  # the base sweeps past the post
    assert g.pose(a) is None and g.pose(b) is None
    hit = g.path(a, b)
    assert hit is not None and hit.obstacle == "seedling_rack.post"
    assert a[0] > hit.pose[0] > b[0]
    assert g.path(a, (20, 60, 42, 0, 0, 34)) is None


def test_an_arm_inside_the_clearance_may_move_away_but_not_further_in() -> None:
    g = CollisionGuard(default_scene())
    start = (0, 88, 70, 0, 0, 10)
    inside = g.pose(start)
    assert inside is not None and inside.obstacle == "tray_1"
    assert g.path(start, (0, 70, 60, 0, 0, 10)) is None  # up, out of the tray
    assert g.path(start, (0, 90, 66, 0, 0, 10)) is not None  # deeper in


def test_a_take_that_would_hit_a_shelf_sends_no_colliding_command() -> None:
    """hello (a waving hand) with a user's layout that puts a rack's post where the wave
    goes; the default scene has no obstacle in this take's way (see docs/physics.md)."""
    take = read_take(HELLO)
    scene = load_scene(RACK)
    r = replay(take, CollisionGuard(scene))
    assert r.refused > 0 and {o for _, o in r.hits} == {"seedling_rack.post"}
    check = CollisionGuard(scene)
    assert [c.seq for c in r.sent if check.pose(c.joints.as_tuple()) is not None] == []
    assert len(r.sent) == len(take)  # every sample got a command: holds while refused
    free = replay(take, CollisionGuard(default_scene()))
    assert free.refused == 0


def test_a_twin_target_through_the_post_holds_the_arm_with_the_reason_in_its_state() -> None:
    now = [100.0]
    hw = RecordingHardware()
    c = Commander(
        "a1",
        DEFAULT,
        hw,
        default_mode="Digital2Real",
        clock=lambda: now[0],
        guard=CollisionGuard(load_scene(RACK)),
    )
    c.motions["hw"] = Motion((30, 60, 42, 0, 0, 34))  # where the arm is
    t_ns = now_ns()
    reply = c.on_target(
        ArmTarget(
            arm="a1",
            correlation_id="c1",
            joints=ArmJoints(
                base=-40, shoulder=60, elbow=42, wrist_pitch=0, wrist_roll=0, gripper=34
            ),
            t_issued_ns=t_ns,
            expires_ns=t_ns + 5_000_000_000,
            issued_by="op",
        ),
        t_ns,
    )
    assert reply is not None and reply.outcome == "accepted"
    for _ in range(100):  # 2 s of control ticks
        now[0] += 0.02
        cmd = c.next_command()
        assert cmd is not None
        hw.sent.append(cmd)
    bases = [cmd.joints.base for cmd in hw.sent]
    assert min(bases) > -40 and bases[-1] == bases[-2]  # stopped short, holding
    st = c.state()
    assert st.status == "halted" and st.collision is not None
    assert st.collision.obstacle == "seedling_rack.post"
    assert st.detail.startswith(f"collision: {st.collision.link} would hit seedling_rack.post")
    check = CollisionGuard(load_scene(RACK))
    assert all(check.pose(cmd.joints.as_tuple()) is None for cmd in hw.sent)
