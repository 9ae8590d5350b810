"""The message contract: round trips, and every kind of bad input rejected."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pydantic import ValidationError

from shared.schemas import (
    ArmJoints,
    ArmTarget,
    GloveSample,
    GreenhouseTelemetry,
    HandAngles,
    Hop,
    LatencyEstimate,
    Prediction,
    ProbeEcho,
    ServiceStatus,
    TrajectoryPoint,
    TwinMode,
)

finger = st.floats(0.0, 45.0, allow_nan=False)
tilt = st.floats(-180.0, 180.0, allow_nan=False)
ns = st.integers(0, 2**63 - 1)
ident = st.from_regex(r"\A[A-Za-z0-9_.-]{1,64}\Z")

hands = st.builds(
    HandAngles,
    thumb=finger,
    index=finger,
    middle=finger,
    ring=finger,
    little=finger,
    palm_x=tilt,
    palm_y=tilt,
)
samples = st.builds(
    GloveSample,
    glove=ident,
    seq=st.integers(0, 2**63 - 1),
    t_sense_ns=ns,
    hand=hands,
    fi=st.none() | st.tuples(*[st.integers(500, 2500)] * 5),
    user=st.none() | ident,
    source=st.sampled_from(["serial", "replay", "synthetic"]),
    hops=st.lists(st.builds(Hop, service=ident, rx_ns=ns, tx_ns=ns), max_size=4).map(tuple),
)


@given(samples)
def test_glove_sample_round_trips_through_json(s: GloveSample) -> None:
    assert GloveSample.from_json(s.to_json()) == s


@given(st.lists(hands, min_size=1, max_size=8), st.integers(0, 2**62), st.data())
def test_prediction_round_trips(traj: list[HandAngles], t: int, data: st.DataObject) -> None:
    points = tuple(
        TrajectoryPoint(t_target_ns=t + 20_000_000 * (i + 1), hand=h) for i, h in enumerate(traj)
    )
    head = data.draw(st.sampled_from(points))
    p = Prediction(
        glove="g",
        seq=1,
        t_sense_ns=t,
        horizon_ms=(head.t_target_ns - t) / 1e6,
        t_target_ns=head.t_target_ns,
        hand=head.hand,
        points=points,
        predictor="blend",
    )
    assert p.v == 2
    assert Prediction.from_json(p.to_json()) == p


def test_a_prediction_is_v2_with_a_consistent_trajectory() -> None:
    hand = HandAngles(thumb=1, index=2, middle=3, ring=4, little=5, palm_x=6, palm_y=7)
    pt = [TrajectoryPoint(t_target_ns=100 + 20 * i, hand=hand) for i in range(1, 4)]
    ok = {"glove": "g", "seq": 1, "t_sense_ns": 100, "predictor": "x", "hand": hand}
    Prediction(**ok, horizon_ms=0.0, t_target_ns=100)  # hold-last: no points, horizon 0
    Prediction(**ok, horizon_ms=40.0, t_target_ns=140, points=tuple(pt))
    bad: list[dict[str, object]] = [
        {"horizon_ms": 20.0, "t_target_ns": 120},  # a horizon without a trajectory
        {"horizon_ms": 20.0, "t_target_ns": 130, "points": tuple(pt)},  # headline not a point
        {"horizon_ms": 20.0, "t_target_ns": 120, "points": (pt[1], pt[0])},  # out of order
        {
            "horizon_ms": 0.0,
            "t_target_ns": 100,
            "points": (pt[0].model_copy(update={"t_target_ns": 90}),),
        },
        {"horizon_ms": 0.0, "t_target_ns": 100, "v": 1},  # v1 (one hand, one instant) is refused
    ]
    for extra in bad:
        with pytest.raises(ValidationError):
            Prediction(**ok, **extra)  # type: ignore[arg-type]
    many = tuple(TrajectoryPoint(t_target_ns=101 + i, hand=hand) for i in range(101))
    with pytest.raises(ValidationError, match="at most 100"):
        Prediction(**ok, horizon_ms=0.0, t_target_ns=201, points=many)


def good_sample_dict() -> dict[str, object]:
    return json.loads(
        GloveSample(
            glove="g1",
            seq=3,
            t_sense_ns=10,
            hand=HandAngles(thumb=1, index=2, middle=3, ring=4, little=5, palm_x=6, palm_y=7),
            source="serial",
            fi=(500, 1000, 1500, 2000, 2500),
        ).to_json()
    )


@pytest.mark.parametrize(
    ("path", "bad"),
    [
        (("hand", "thumb"), 45.01),  # finger angle over 45°
        (("hand", "index"), -0.1),  # finger angle under 0°
        (("hand", "palm_x"), 180.5),  # tilt out of bounds
        (("fi",), [499, 1000, 1500, 2000, 2500]),  # FI under 500
        (("fi",), [500, 1000, 1500, 2000, 2501]),  # FI over 2500
        (("fi",), [500, 1000, 1500, 2000]),  # four fingers
        (("seq",), -1),
        (("seq",), "3"),  # wrong type: strict, no coercion
        (("t_sense_ns",), 1.5),
        (("v",), 2),  # unknown schema version
        (("glove",), "a/b"),  # would break the topic
        (("glove",), ""),
        (("source",), "camera"),
    ],
)
def test_out_of_range_and_wrong_types_rejected(path: tuple[str, ...], bad: object) -> None:
    d = good_sample_dict()
    target = d
    for key in path[:-1]:
        target = target[key]  # type: ignore[assignment]
    target[path[-1]] = bad  # type: ignore[index]
    with pytest.raises(ValidationError):
        GloveSample.model_validate_json(json.dumps(d))


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity"])
def test_nan_and_infinity_rejected(literal: str) -> None:
    text = json.dumps(good_sample_dict()).replace('"palm_y": 7.0', f'"palm_y": {literal}')
    assert literal in text
    with pytest.raises(ValidationError):
        GloveSample.model_validate_json(text)
    with pytest.raises(ValidationError):
        HandAngles(thumb=1, index=2, middle=3, ring=4, little=5, palm_x=math.nan, palm_y=0)


def test_unknown_fields_rejected_at_every_level() -> None:
    d = good_sample_dict()
    d["extra"] = 1
    with pytest.raises(ValidationError, match="extra"):
        GloveSample.model_validate_json(json.dumps(d))
    d = good_sample_dict()
    d["hand"]["wrist"] = 3  # type: ignore[index]
    with pytest.raises(ValidationError):
        GloveSample.model_validate_json(json.dumps(d))


def test_models_are_frozen() -> None:
    s = GloveSample.model_validate_json(json.dumps(good_sample_dict()))
    with pytest.raises(ValidationError):
        s.seq = 4  # type: ignore[misc]


def test_hand_angles_array_round_trip_and_shape_check() -> None:
    h = HandAngles(thumb=1, index=2, middle=3, ring=4, little=5, palm_x=-6, palm_y=7)
    assert HandAngles.from_array(h.as_array()) == h
    with pytest.raises(ValueError, match="7 angles"):
        HandAngles.from_array([1, 2, 3])


def test_other_messages_validate_their_ranges() -> None:
    with pytest.raises(ValidationError):
        ArmJoints(base=181, shoulder=0, elbow=0, wrist_pitch=0, wrist_roll=0, gripper=0)
    joints = ArmJoints(base=0, shoulder=0, elbow=0, wrist_pitch=0, wrist_roll=0, gripper=0)
    with pytest.raises(ValidationError):
        ArmTarget(
            arm="a1",
            correlation_id="bad id with spaces",
            joints=joints,
            t_issued_ns=1,
            expires_ns=2,
            issued_by="op",
        )
    with pytest.raises(ValidationError):
        TwinMode(mode="Real2Real", version=1, t_ns=1, by="admin")  # type: ignore[arg-type]
    with pytest.raises(ValidationError):
        ServiceStatus(service="x", state="maybe", t_ns=1)  # type: ignore[arg-type]
    with pytest.raises(ValidationError):
        GreenhouseTelemetry(node="n1", seq=1, t_ns=1, humidity_pct=101)
    with pytest.raises(ValidationError):
        LatencyEstimate(
            link="edge",
            t_ns=1,
            one_way_ms=1,
            one_way_p99_ms=2,
            offset_ms=0,
            offset_uncertainty_ms=-1,
            n=1,
        )
    echo = ProbeEcho(origin="a", peer="b", seq=1, t1_ns=1, t2_ns=2, t3_ns=3)
    assert ProbeEcho.from_json(echo.to_json()) == echo
