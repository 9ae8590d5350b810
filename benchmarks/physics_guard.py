"""The collision guard on every real recording, and its cost per command.

Replays each take through the arm commander offline (Real2Digital, 50 Hz on a simulated
clock, a recording stand-in for the serial driver) with the scene's guard in the path, and
checks every command that was sent against the scene once more, pose by pose. Prints how
often the guard held the arm (commands, takes, which link hit which object), how many sent
commands collide (must be 0), and the guard's time per command (`CollisionGuard.path`, the
call in the sample → frame path), p50/p99/max, on the wall clock and in CPU time.

    .venv/bin/python benchmarks/physics_guard.py --data ../shared/data/asl_dataglove
    .venv/bin/python benchmarks/physics_guard.py --scene my_layout.json --every 5
"""

from __future__ import annotations

import argparse
import collections
import logging
import platform
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from shared.armmodel.guard import Collision, CollisionGuard
from shared.armmodel.scene import load_scene
from shared.recordings import load_recordings
from tests.physics.replay import replay


class TimedGuard(CollisionGuard):
    """The real guard, timing each path check (the commander's one call per command)."""

    times_s: list[float]  # wall clock
    cpu_s: list[float]  # this thread's CPU time: what the check costs, without the waits
    # of a loaded machine's scheduler (which the wall clock includes)

    def path(self, start: Sequence[float], end: Sequence[float]) -> Collision | None:
        t0, c0 = time.perf_counter(), time.thread_time()
        hit = super().path(start, end)
        self.cpu_s.append(time.thread_time() - c0)
        self.times_s.append(time.perf_counter() - t0)
        return hit


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    root = Path(__file__).resolve().parents[1]
    ap.add_argument("--data", type=Path, default=root.parent / "shared/data/asl_dataglove")
    ap.add_argument("--scene", type=Path, default=None, help="layout file (default scene)")
    ap.add_argument("--every", type=int, default=1, help="replay every n-th take")
    args = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)  # one warning per refusal otherwise
    scene = load_scene(args.scene)
    guard = TimedGuard(scene)
    guard.times_s, guard.cpu_s = [], []
    check = CollisionGuard(scene)  # a second instance: no shared cache with the one timed
    takes = load_recordings([args.data])[:: args.every]
    t0 = time.perf_counter()
    commands = held = colliding_sent = 0
    takes_hit: collections.Counter[str] = collections.Counter()
    pairs: collections.Counter[tuple[str, str]] = collections.Counter()
    for take in takes:
        r = replay(take, guard)
        commands += len(r.sent)
        held += r.refused
        for link, obstacle in r.hits:
            pairs[(link, obstacle)] += 1
        if r.refused:
            takes_hit[f"{take.user}/{take.sign}_seg{take.seg:02d}"] = r.refused
        colliding_sent += sum(check.pose(c.joints.as_tuple()) is not None for c in r.sent)
    wall = time.perf_counter() - t0
    us = np.array(guard.times_s) * 1e6
    cpu = np.array(guard.cpu_s) * 1e6
    print(f"scene: {scene.name} (clearance {scene.clearance_m * 1000:.0f} mm)")
    print(
        f"machine: {platform.node()} {platform.processor() or platform.machine()}, "
        f"python {platform.python_version()}"
    )
    print()
    print("| takes | commands | held by the guard | takes held | sent that collide |")
    print("|---|---|---|---|---|")
    print(
        f"| {len(takes)} | {commands} | {held} ({100 * held / max(commands, 1):.3f} %) "
        f"| {len(takes_hit)} ({100 * len(takes_hit) / max(len(takes), 1):.2f} %) "
        f"| {colliding_sent} |"
    )
    print()
    print("| guard per command | p50 µs | p99 µs | p99.9 µs | max µs | over 1 ms | checks |")
    print("|---|---|---|---|---|---|---|")
    for label, xs in (("wall clock", us), ("thread CPU time", cpu)):
        print(
            f"| CollisionGuard.path, {label} | {np.percentile(xs, 50):.1f} "
            f"| {np.percentile(xs, 99):.1f} | {np.percentile(xs, 99.9):.1f} | {xs.max():.1f} "
            f"| {int((xs > 1000).sum())} | {len(xs)} |"
        )
    print()
    if pairs:
        print("| link | obstacle | takes |")
        print("|---|---|---|")
        for (link, obstacle), n in pairs.most_common():
            print(f"| {link} | {obstacle} | {n} |")
        print()
        print("takes held most:", ", ".join(f"{k} ({v})" for k, v in takes_hit.most_common(8)))
    print(f"wall {wall:.1f} s")


if __name__ == "__main__":
    main()
