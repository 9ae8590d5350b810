"""Topic builders and parsers, the catalogue, and the generated docs."""

from __future__ import annotations

import pytest

from shared import docgen
from shared.errors import TopicError
from shared.topics import CATALOGUE, GLOVE_SAMPLE, STATUS, TWIN_MODE, spec_for


def test_build_and_parse_round_trip() -> None:
    topic = GLOVE_SAMPLE.topic("gh1", glove="left-7")
    assert topic == "greentwin/gh1/glove/left-7/sample"
    assert GLOVE_SAMPLE.parse(topic) == {"site": "gh1", "glove": "left-7"}
    assert spec_for(topic) == (GLOVE_SAMPLE, {"site": "gh1", "glove": "left-7"})
    assert TWIN_MODE.topic("gh1") == "greentwin/gh1/twin/mode"


def test_filters_fill_wildcards() -> None:
    assert GLOVE_SAMPLE.filter() == "greentwin/+/glove/+/sample"
    assert GLOVE_SAMPLE.filter("gh1", glove="g2") == "greentwin/gh1/glove/g2/sample"
    with pytest.raises(TopicError):
        GLOVE_SAMPLE.filter("gh1", arm="a1")


@pytest.mark.parametrize("bad", ["", "a/b", "+", "#", "x" * 65, "sp ace"])
def test_invalid_levels_refused(bad: str) -> None:
    with pytest.raises(TopicError):
        GLOVE_SAMPLE.topic("gh1", glove=bad)
    with pytest.raises(TopicError):
        STATUS.topic(bad, service="x", instance="main")


def test_missing_parameter_refused() -> None:
    with pytest.raises(TopicError):
        GLOVE_SAMPLE.topic("gh1")


@pytest.mark.parametrize(
    "topic",
    ["greentwin/gh1/glove/g1", "other/gh1/glove/g1/sample", "greentwin/gh1/glove/g1/sample/x"],
)
def test_foreign_topics_do_not_parse(topic: str) -> None:
    assert GLOVE_SAMPLE.parse(topic) is None


def test_catalogue_is_consistent() -> None:
    names = [s.name for s in CATALOGUE]
    assert len(names) == len(set(names))
    patterns = [s.pattern for s in CATALOGUE]
    assert len(patterns) == len(set(patterns))
    for s in CATALOGUE:
        assert s.qos in (0, 1, 2)
        assert s.expiry_s is None or s.expiry_s > 0
        # Each concrete topic parses back to its own spec and no other.
        topic = s.topic("gh1", **{p: "x1" for p in s.params})
        assert spec_for(topic) == (s, {"site": "gh1", **{p: "x1" for p in s.params}})


def test_generated_docs_are_fresh() -> None:
    stale = docgen.stale()
    assert not stale, f"run `greentwin docs`; stale: {[str(p) for p in stale]}"
