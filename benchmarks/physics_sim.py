"""The Digital2Digital physics arm's step rate: MuJoCo stepping arm.xml in the default
scene (gravity, the servos' torque limits, contacts), as the arm commander's driver does.

Two numbers: steps/s flat out (one core, the model alone), and the CPU share real-time
stepping (500 steps/s at the 2 ms timestep) costs, both with the arm driven through a
real take's poses so the servos work and contacts with the trays happen.

    .venv/bin/python benchmarks/physics_sim.py --seconds 10
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from services.arm_commander.config import DEFAULT
from services.arm_commander.physics_arm import PhysicsArm
from shared.armmodel.guard import CollisionGuard
from shared.armmodel.scene import load_scene
from shared.recordings import read_take
from tests.physics.replay import replay

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated time per run")
    ap.add_argument("--scene", type=Path, default=None)
    ap.add_argument(
        "--take", type=Path, default=ROOT / "tests/fixtures/asl_small/001/hello_seg00.csv"
    )
    args = ap.parse_args()
    scene = load_scene(args.scene)
    poses = [c.joints.as_tuple() for c in replay(read_take(args.take), CollisionGuard(scene)).sent]
    # Flat out: command a new pose every 20 ms of simulated time, step as fast as possible.
    arm = PhysicsArm(scene, DEFAULT.safe_pose())
    arm.advance(0.0)
    t0 = time.perf_counter()
    t = 0.0
    while t < args.seconds:
        t += 0.02
        arm.command(t, poses[int(t / 0.02) % len(poses)])
    arm.advance(t)
    wall = time.perf_counter() - t0
    flat = arm.steps / wall
    # Real time: the commander's 50 Hz commands with the physics caught up on each one.
    rt = PhysicsArm(scene, DEFAULT.safe_pose())
    start = time.monotonic()
    rt.advance(start)
    c0 = time.process_time()
    i = 0
    while time.monotonic() - start < min(args.seconds, 5.0):
        i += 1
        rt.command(time.monotonic(), poses[i % len(poses)])
        time.sleep(0.02)
    real = time.monotonic() - start
    cpu = time.process_time() - c0
    print(
        f"scene: {scene.name}; take {args.take.name}; "
        f"timestep {arm.model.opt.timestep * 1000:.0f} ms"
    )
    print(f"machine: {platform.node()} {platform.machine()}, python {platform.python_version()}")
    print()
    print("| run | simulated s | steps | wall s | steps/s | CPU of one core |")
    print("|---|---|---|---|---|---|")
    print(f"| flat out | {args.seconds:.1f} | {arm.steps} | {wall:.2f} | {flat:,.0f} | 100 % |")
    print(
        f"| real time, 50 Hz commands | {real:.1f} | {rt.steps} | {real:.2f} | "
        f"{rt.steps / real:,.0f} | {100 * cpu / real:.1f} % |"
    )


if __name__ == "__main__":
    main()
