"""The same-instant scorer on hand-made trajectories: a known lag gives a known error."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from services.arm_commander.config import DEFAULT
from services.arm_commander.mapping import hand_to_joints
from services.latency_probe.consumers import command_view, twin_views
from services.predictor.evaluate import ErrorSum
from services.stack.same_instant import (
    Truth,
    arm_normalizer,
    arm_rows,
    driven_joints,
    reach_latency_ms,
    score_arm,
    score_hand,
)
from shared.handmath import MinMaxNormalizer
from shared.schemas import ARM_JOINTS, JOINTS, ArmJoints, HandAngles

NORM = MinMaxNormalizer(JOINTS, (0.0,) * 5 + (-180.0, -90.0), (45.0,) * 5 + (180.0, 90.0))
T = np.arange(0.0, 6000.0, 20.0)  # 50 Hz, ms
SLOPE = 0.01  # degrees per ms = 10 °/s
INDEX = JOINTS.index("index")


def ramp() -> Truth:
    v = np.full((len(T), 7), 5.0)
    v[:, INDEX] = 5.0 + SLOPE * T
    return Truth.build(T, v)


def test_a_ramp_shown_with_a_lag_has_error_slope_times_lag() -> None:
    truth = ramp()
    at = np.arange(500.0, 5500.0, 16.7)  # the consumer's own instants, off the sample grid
    for lag in (0.0, 20.0, 45.0):
        shown, _ = truth.at(at - lag)
        raw, _ = truth.at(at - 60.0)
        res = score_hand("twin_state", at, shown, raw, truth, NORM)
        assert res["n"] == len(at)
        assert res["shown"]["rmse_deg_by_joint"]["index"] == pytest.approx(SLOPE * lag, abs=1e-9)
        assert res["raw"]["rmse_deg_by_joint"]["index"] == pytest.approx(SLOPE * 60.0)
        # normalized as evaluate does: (error / span)², the mean over the seven joints
        assert res["shown"]["mse"] == pytest.approx((SLOPE * lag / 45.0) ** 2 / 7)
        assert res["raw"]["rmse_deg"] == pytest.approx(np.sqrt((SLOPE * 60.0) ** 2 / 7))
        assert res["shown_vs_raw"] == pytest.approx((lag / 60.0) ** 2)


def test_the_same_numbers_as_evaluate() -> None:
    rng = np.random.default_rng(0)
    truth_v = rng.uniform(0, 45, (50, 7))
    truth_v[:, 5:] = rng.uniform(-60, 60, (50, 2))
    truth = Truth.build(np.arange(50) * 20.0, truth_v)
    shown = truth_v + rng.normal(0, 2.0, truth_v.shape)
    res = score_hand("x", np.arange(50) * 20.0, shown, truth_v, truth, NORM)
    acc = ErrorSum()
    acc.add(NORM.transform(shown), NORM.transform(truth_v), NORM)
    assert res["shown"]["mse"] == pytest.approx(acc.summary()["mse"]["overall"])
    assert res["shown"]["rmse_deg"] == pytest.approx(acc.summary()["rmse_deg"]["overall"])
    assert res["raw"]["mse"] == pytest.approx(0.0, abs=1e-20)


def test_palm_angles_are_compared_across_the_wrap_and_holes_are_left_out() -> None:
    v = np.full((len(T), 7), 10.0)
    v[:, 5] = 179.0  # roll at the wrap
    truth = Truth.build(T, v)
    at = np.array([1000.0, 2000.0])
    shown = np.full((2, 7), 10.0)
    shown[:, 5] = -179.0  # 2° away, not 358°
    res = score_hand("twin_state", at, shown, shown, truth, NORM)
    assert res["shown"]["rmse_deg_by_joint"]["palm_x"] == pytest.approx(2.0)
    # the truth rolling through ±180 between two samples is interpolated the short way
    v2 = v.copy()
    v2[1::2, 5] = -179.0
    got, ok = Truth.build(T, v2).at(np.array([30.0]))
    assert ok.all() and abs(abs(got[0, 5]) - 180.0) < 1e-9
    # samples lost on the way: an instant in the hole is not guessed
    keep = (T < 2000) | (T > 2400)
    holey = Truth.build(T[keep], v[keep])
    _, ok = holey.at(np.array([1500.0, 2200.0, 3000.0, -5.0, 7000.0]))
    assert ok.tolist() == [True, False, True, False, False]
    missing_raw = np.full((3, 7), np.nan)
    res = score_hand("page", np.array([100.0, 200.0, 300.0]), shown[:1].repeat(3, 0), missing_raw,
                     truth, NORM)  # fmt: skip
    assert res["n"] == 0 and res["shown"] is None


def test_within_takes_leaves_out_the_jump_to_a_new_take() -> None:
    v = np.full((len(T), 7), 5.0)
    v[T >= 3000, INDEX] = 30.0  # the replay jumps to the next take at 3 s
    truth = Truth.build(T, v, take_starts_ms=[0.0, 3000.0])
    at = np.arange(100.0, 5900.0, 20.0) + 5.0
    raw, _ = truth.at(at - 50.0)  # 50 ms behind: wrong for 50 ms after the jump
    res = score_hand("twin_state", at, raw, raw, truth, NORM, take_window_ms=150.0)
    assert res["raw"]["rmse_deg"] > 0.5
    inside = res["within_takes"]
    assert inside["raw"]["rmse_deg"] == pytest.approx(0.0, abs=1e-9)
    # left out: from the last sample of the old take (2980 ms) to 150 ms into the new one (and
    # the first 150 ms of the first take)
    assert inside["n"] == res["n"] - int((((at > 2980) & (at < 3150)) | (at < 150)).sum())


def arm_truth() -> Truth:
    """Fingers closing at 10 °/s (the elbow follows their mean), the palm level."""
    v = np.zeros((len(T), 7))
    v[:, :5] = 2.0 + SLOPE * T[:, None] * 0.5
    return Truth.build(T, v)


def test_the_arm_aimed_late_has_the_mapped_error_normalized_by_joint_range() -> None:
    truth = arm_truth()
    t_cmd = np.arange(1000.0, 5000.0, 20.0)
    lag = 40.0
    hands_late, _ = truth.at(t_cmd - lag)
    hands_raw, _ = truth.at(t_cmd - 80.0)
    aim = np.array([hand_to_joints(HandAngles.from_array(h), DEFAULT) for h in hands_late])
    raw = np.array([hand_to_joints(HandAngles.from_array(h), DEFAULT) for h in hands_raw])
    rows = [
        {
            "t_ns": str(int((t - reach_latency_ms(DEFAULT)) * 1e6)),
            "source": "glove",
            "t_reach_ns": str(int(t * 1e6)),
            "input_seq": "",
            **{f"j_{j}": "0" for j in ARM_JOINTS},
            **{f"aim_{j}": str(a[i]) for i, j in enumerate(ARM_JOINTS)},
            **{f"raw_{j}": str(r[i]) for i, j in enumerate(ARM_JOINTS)},
        }
        for t, a, r in zip(t_cmd, aim, raw, strict=True)
    ]
    rows.append({**rows[0], "source": "watchdog"})  # not following the glove: not scored
    got = arm_rows(rows, {}, DEFAULT)
    assert got.source == "fields" and len(got.t_reach_ms) == len(t_cmd)
    res = score_arm(got, truth, DEFAULT)
    assert res["joints"] == ["base", "shoulder", "elbow", "gripper"]
    # elbow = fingers_mean 0..45° → 0..110°: slope 0.005 °/ms × 110/45
    elbow_slope = SLOPE * 0.5 * 110.0 / 45.0
    assert res["shown"]["rmse_deg_by_joint"]["elbow"] == pytest.approx(elbow_slope * lag, rel=1e-3)
    assert res["raw"]["rmse_deg_by_joint"]["elbow"] == pytest.approx(elbow_slope * 80.0, rel=1e-3)
    span = DEFAULT.joints["elbow"].max_deg - DEFAULT.joints["elbow"].min_deg
    g_slope = SLOPE * 0.5 * 63.0 / 45.0  # gripper: grip 0..45° → 2..65°
    g_span = DEFAULT.joints["gripper"].max_deg - DEFAULT.joints["gripper"].min_deg
    want = ((elbow_slope * lag / span) ** 2 + (g_slope * lag / g_span) ** 2) / 4
    assert res["shown"]["mse"] == pytest.approx(want, rel=1e-3)
    assert res["shown_vs_raw"] == pytest.approx(0.25, rel=1e-3)
    assert arm_normalizer(DEFAULT, driven_joints(DEFAULT)).names == tuple(res["joints"])


def test_without_aim_the_arm_aimed_at_the_sample_it_acted_on() -> None:
    truth = arm_truth()
    by_seq = {i: list(truth.v[i]) for i in range(len(T))}
    rows = []
    for i in range(50, 250):
        acted = i - 3  # the sample it got, 60 ms old; every other command carries no hop
        rows.append(
            {
                "t_ns": str(int(T[i] * 1e6)),
                "source": "glove",
                "t_reach_ns": "",
                "input_seq": str(acted) if i % 2 == 0 else "",
                **{f"j_{j}": "1" for j in ARM_JOINTS},
                **{f"aim_{j}": "" for j in ARM_JOINTS},
                **{f"raw_{j}": "" for j in ARM_JOINTS},
            }
        )
    got = arm_rows(rows, by_seq, DEFAULT)
    assert got.source == "derived"
    assert got.t_reach_ms[0] == pytest.approx(T[50] + reach_latency_ms(DEFAULT))
    np.testing.assert_allclose(got.aim, got.aim_raw)
    np.testing.assert_allclose(got.aim[1], got.aim[0])  # carried forward to the next command
    res = score_arm(got, truth, DEFAULT)
    assert res["aim_from"] == "derived" and res["shown_vs_raw"] == pytest.approx(1.0)
    assert res["commanded"]["rmse_deg"] > res["shown"]["rmse_deg"]


HAND = HandAngles(thumb=1, index=2, middle=3, ring=4, little=5, palm_x=6, palm_y=7)
PRED = HandAngles(thumb=11, index=12, middle=13, ring=14, little=15, palm_x=16, palm_y=17)


def test_the_twin_adapter_prefers_the_new_fields_and_derives_without_them() -> None:
    old = SimpleNamespace(glove="g", real=HAND, real_seq=7, predicted=PRED, shown="predicted")
    none = SimpleNamespace(glove="h", real=None, real_seq=None, predicted=None, shown="none")
    views = twin_views(SimpleNamespace(t_ns=1000, hands=(old, none)))
    assert len(views) == 1
    assert views[0].source == "derived" and views[0].t_ns == 1000
    assert views[0].shown == tuple(PRED.as_array()) and views[0].raw == tuple(HAND.as_array())
    new = SimpleNamespace(**vars(old), shown_hand=HAND, shown_for_ns=990)
    (view,) = twin_views(SimpleNamespace(t_ns=1000, hands=(new,)))
    assert view.source == "fields" and view.t_ns == 990 and view.shown == tuple(HAND.as_array())
    assert view.base_lag_ms is None  # which sample the trajectory came from: not said
    later = SimpleNamespace(
        **vars(new), real_t_sense_ns=60_000_000, predicted_t_sense_ns=40_000_000, trajectory=(1,)
    )
    (view,) = twin_views(SimpleNamespace(t_ns=1000, hands=(later,)))
    assert view.base_lag_ms == pytest.approx(20.0)  # one sample older than the real one


def test_the_command_adapter_reads_aim_when_the_commander_sends_it() -> None:
    j = ArmJoints(base=1, shoulder=2, elbow=3, wrist_pitch=0, wrist_roll=0, gripper=4)
    hop = SimpleNamespace(service="glove_ingest", rx_ns=5, tx_ns=6)
    old = SimpleNamespace(arm="a", seq=1, t_ns=100, source="glove", joints=j, hops=(hop,))
    v = command_view(old)
    assert v.t_reach_ns is None and v.aim is None and v.ingest_tx_ns == 6
    new = SimpleNamespace(**vars(old), t_reach_ns=120, aim=j, aim_raw=j)
    v = command_view(new)
    assert v.t_reach_ns == 120 and v.aim == j.as_tuple() and v.aim_raw == j.as_tuple()
