"""The load generator's pre-encoded payloads are messages the services accept."""

from __future__ import annotations

import json

from benchmarks.loadgen import POINT_OFFSETS_NS, Templates
from shared.schemas import GloveSample, Prediction


def test_filled_templates_validate_with_their_glove_seq_and_stamps() -> None:
    tpl = Templates()
    stamp = 1_765_000_000_123_456_789
    sample = GloveSample.model_validate_json(tpl.fill(tpl.samples[3], b"g007", 42, stamp))
    assert (sample.glove, sample.seq, sample.t_sense_ns) == ("g007", 42, stamp)
    raw = tpl.fill(tpl.predictions[3], b"g007", 42, stamp, POINT_OFFSETS_NS)
    pred = Prediction.model_validate_json(raw)  # v2: a trajectory after the sample
    assert (pred.glove, pred.seq, pred.t_sense_ns) == ("g007", 42, stamp)
    assert [p.t_target_ns - stamp for p in pred.points] == list(POINT_OFFSETS_NS)
    assert pred.t_target_ns == pred.points[0].t_target_ns
    assert "1234567890" not in json.dumps(json.loads(raw))  # no placeholder left
