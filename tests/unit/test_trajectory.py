"""The one sampler of predicted trajectories (`shared/trajectory.py`) on hand-made ones."""

from __future__ import annotations

import numpy as np
import pytest

from shared.schemas import JOINTS, GloveSample, HandAngles, Prediction, TrajectoryPoint
from shared.trajectory import MAX_AFTER_NS, knots, sample_at

MS = 1_000_000
T0 = 1_700_000_000_000_000_000


def hand(thumb: float = 0.0, palm_x: float = 0.0, palm_y: float = 0.0) -> HandAngles:
    return HandAngles(
        thumb=thumb, index=thumb / 2, middle=0, ring=0, little=45, palm_x=palm_x, palm_y=palm_y
    )


def real(t_ns: int = T0, seq: int = 10, glove: str = "g1", **angles: float) -> GloveSample:
    return GloveSample(glove=glove, seq=seq, t_sense_ns=t_ns, hand=hand(**angles), source="replay")


def prediction(base: GloveSample, hands: list[HandAngles], head: int = 0) -> Prediction:
    """Points every 20 ms after the base sample; the headline is point `head`."""
    pts = tuple(
        TrajectoryPoint(t_target_ns=base.t_sense_ns + 20 * MS * (i + 1), hand=h)
        for i, h in enumerate(hands)
    )
    return Prediction(
        glove=base.glove,
        seq=base.seq,
        t_sense_ns=base.t_sense_ns,
        horizon_ms=20.0 * (head + 1),
        t_target_ns=pts[head].t_target_ns,
        hand=pts[head].hand,
        points=pts,
        predictor="test",
    )


def angles(s: object) -> list[float]:
    assert s is not None
    return list(s.hand.as_array())  # type: ignore[attr-defined]


def test_between_two_knots_the_angles_are_linear_from_the_real_sample_on() -> None:
    r = real(thumb=10.0)
    p = prediction(r, [hand(thumb=20.0), hand(thumb=40.0)])
    # at the real sample's sense time: the real sample itself
    got = sample_at(T0, r, p)
    assert got is not None and got.hand == r.hand and got.predicted is False
    # a quarter of the way to the first point, then between the two points
    got = sample_at(T0 + 5 * MS, r, p)
    assert got is not None and got.predicted is True
    assert got.hand.thumb == pytest.approx(12.5) and got.hand.index == pytest.approx(6.25)
    assert sample_at(T0 + 30 * MS, r, p).hand.thumb == pytest.approx(30.0)  # type: ignore[union-attr]
    assert sample_at(T0 + 40 * MS, r, p).hand.thumb == pytest.approx(40.0)  # type: ignore[union-attr]
    # a joint that does not move stays where it is
    assert all(
        x == 45.0 for x in (sample_at(T0 + t * MS, r, p).hand.little for t in range(0, 41, 3))
    )  # type: ignore[union-attr]


def test_past_the_last_point_it_holds_it_and_never_extrapolates_then_none() -> None:
    r = real(thumb=0.0)
    p = prediction(r, [hand(thumb=10.0), hand(thumb=20.0)])
    last = T0 + 40 * MS
    for dt in (1 * MS, 50 * MS, MAX_AFTER_NS):
        got = sample_at(last + dt, r, p)
        assert got is not None and got.hand.thumb == 20.0  # held, not 20 + slope·dt
    assert sample_at(last + MAX_AFTER_NS + 1, r, p) is None  # too far: the consumer decides
    assert sample_at(last + 30 * MS, r, p, max_after_ns=20 * MS) is None


def test_before_the_first_knot_it_is_clamped_then_too_old() -> None:
    r = real(thumb=5.0)
    p = prediction(r, [hand(thumb=10.0)])
    got = sample_at(T0 - 10 * MS, r, p)
    assert got is not None and got.hand.thumb == 5.0 and got.predicted is False
    assert sample_at(T0 - 10 * MS, r, p, max_before_ns=5 * MS) is None


def test_a_newer_real_sample_supersedes_the_points_before_it() -> None:
    old = real(T0, seq=10, thumb=0.0)
    p = prediction(old, [hand(thumb=10.0), hand(thumb=20.0), hand(thumb=30.0)])
    new = real(T0 + 50 * MS, seq=11, thumb=20.0)  # later than two points, and off them
    assert [t for t, _ in knots(new, p)] == [T0 + 50 * MS, T0 + 60 * MS]
    assert sample_at(T0 + 50 * MS, new, p).hand.thumb == 20.0  # type: ignore[union-attr]
    # the older trajectory's motion after the new sample (+5° by T0 + 60 ms), from it
    assert sample_at(T0 + 55 * MS, new, p).hand.thumb == pytest.approx(22.5)  # type: ignore[union-attr]
    # once the real sample is past every point, the trajectory has nothing to add
    newest = real(T0 + 80 * MS, seq=13, thumb=1.0)
    got = sample_at(T0 + 90 * MS, newest, p)
    assert got is not None and got.hand == newest.hand and got.predicted is False


def test_the_palm_tilts_interpolate_the_short_way_round() -> None:
    r = real(palm_x=170.0, palm_y=-175.0)
    p = prediction(r, [hand(palm_x=-170.0, palm_y=175.0)])
    got = sample_at(T0 + 10 * MS, r, p)
    assert got is not None
    assert got.hand.palm_x == pytest.approx(180.0) or got.hand.palm_x == pytest.approx(-180.0)
    assert abs(got.hand.palm_y) == pytest.approx(180.0)
    quarter = sample_at(T0 + 5 * MS, r, p)
    assert quarter is not None and quarter.hand.palm_x == pytest.approx(175.0)
    assert quarter.hand.palm_y == pytest.approx(-177.5)


def test_without_a_real_sample_the_points_alone_and_nothing_without_either() -> None:
    r = real(thumb=0.0)
    p = prediction(r, [hand(thumb=10.0), hand(thumb=30.0)])
    got = sample_at(T0 + 30 * MS, None, p)
    assert got is not None and got.hand.thumb == pytest.approx(20.0) and got.predicted
    assert sample_at(T0 + 30 * MS, None, None) is None
    only_real = sample_at(T0 + 30 * MS, r, None)
    assert only_real is not None and only_real.hand == r.hand and not only_real.predicted


def test_a_prediction_of_another_glove_is_ignored() -> None:
    r = real(thumb=3.0)
    p = prediction(real(glove="other"), [hand(thumb=40.0)])
    got = sample_at(T0 + 20 * MS, r, p)
    assert got is not None and got.hand == r.hand and not got.predicted


def test_a_hold_last_prediction_has_no_points_and_yields_the_sample() -> None:
    r = real(thumb=7.0)
    hold = Prediction(
        glove="g1", seq=r.seq, t_sense_ns=r.t_sense_ns, horizon_ms=0.0, t_target_ns=r.t_sense_ns,
        hand=r.hand, predictor="hold",
    )  # fmt: skip
    got = sample_at(T0 + 15 * MS, r, hold)
    assert got is not None and got.hand == r.hand and not got.predicted


def test_the_result_stays_inside_the_message_bounds() -> None:
    rng = np.random.default_rng(3)
    for _ in range(200):
        lo = np.array([0, 0, 0, 0, 0, -180, -180.0])
        hi = np.array([45, 45, 45, 45, 45, 180, 180.0])
        pts = [HandAngles.from_array(rng.uniform(lo, hi)) for _ in range(3)]
        r = GloveSample(
            glove="g1", seq=1, t_sense_ns=T0, hand=HandAngles.from_array(rng.uniform(lo, hi)),
            source="replay",
        )  # fmt: skip
        p = prediction(r, pts)
        got = sample_at(T0 + int(rng.uniform(0, 60)) * MS, r, p)
        assert got is not None
        a = got.hand.as_array()
        assert np.all(a >= lo) and np.all(a <= hi), dict(zip(JOINTS, a, strict=True))


def test_a_trajectory_from_an_older_sample_is_its_motion_from_the_newest_sample() -> None:
    """The newest sample reached the consumer before the prediction made from it: the held
    prediction is one sample older. Its points are not mixed in as they are (a kink from the
    new sample back onto the old path); the path is shifted to start at the new sample."""
    base = real(T0, seq=10, thumb=0.0)
    ramp = prediction(base, [hand(thumb=5.0 * k) for k in range(1, 6)])  # 0.25°/ms
    new = real(T0 + 20 * MS, seq=11, thumb=9.0)  # 4° ahead of where the path said
    ks = knots(new, ramp)
    assert [t for t, _ in ks] == [T0 + 20 * MS * k for k in range(1, 6)]
    assert [a[0] for _, a in ks] == pytest.approx([9.0, 14.0, 19.0, 24.0, 29.0])
    for dt, want in ((20, 9.0), (30, 11.5), (45, 15.25), (60, 19.0)):
        got = sample_at(T0 + dt * MS, new, ramp)
        assert got is not None and got.hand.thumb == pytest.approx(want), dt
        assert got.hand.index == pytest.approx(want / 2) and got.hand.little == 45.0
    # the same prediction with its own base sample: the points as they are
    assert [a[0] for _, a in knots(base, ramp)] == pytest.approx([0, 5, 10, 15, 20, 25])
    # a prediction from a newer sample than the real one held: its points as they are
    newer = prediction(real(T0 + 40 * MS, seq=12), [hand(thumb=7.0)])
    assert [a[0] for _, a in knots(new, newer)] == pytest.approx([9.0, 7.0])


def test_after_a_jump_the_old_trajectory_never_swings_back() -> None:
    """A replay's new take (or a restart): the newest sample is far from where the older
    trajectory goes; shown stays by the new sample (plus the old path's small motion)."""
    old = real(T0, seq=10, thumb=5.0, palm_x=-4.0, palm_y=0.0)
    p = prediction(old, [hand(thumb=5.0, palm_x=-4.0 + k, palm_y=0.0) for k in range(1, 6)])
    jump = real(T0 + 20 * MS, seq=12, thumb=30.0, palm_x=137.0, palm_y=62.0)
    for dt in range(20, 101, 5):
        got = sample_at(T0 + dt * MS, jump, p)
        assert got is not None
        assert abs(got.hand.palm_x - 137.0) <= 4.0 and abs(got.hand.palm_y - 62.0) < 1e-9
        assert got.hand.thumb == pytest.approx(30.0)


def test_the_shift_takes_the_palm_tilts_the_short_way_and_keeps_them_in_range() -> None:
    base = real(T0, seq=10, palm_x=170.0, palm_y=10.0)
    # the roll turns on through ±180°, 4° a sample
    p = prediction(
        base, [hand(palm_x=(170.0 + 4 * k + 180) % 360 - 180, palm_y=10.0) for k in range(1, 5)]
    )
    new = real(T0 + 20 * MS, seq=11, palm_x=-178.0, palm_y=10.0)  # the path said 174: 8° on
    rolls = [a[5] for _, a in knots(new, p)]
    assert rolls == pytest.approx([-178.0, -174.0, -170.0, -166.0])
    got = sample_at(T0 + 30 * MS, new, p)
    assert got is not None and got.hand.palm_x == pytest.approx(-176.0)
    # fingers shifted past their range are held inside it
    base = real(T0, seq=10, thumb=40.0)
    p = prediction(base, [hand(thumb=42.0), hand(thumb=44.0)])
    new = real(T0 + 20 * MS, seq=11, thumb=44.0)
    assert [a[0] for _, a in knots(new, p)] == pytest.approx([44.0, 45.0])
