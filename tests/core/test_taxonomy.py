"""Tests of alice_gym.core.taxonomy: the whole of report Table 2 (section 4.1)."""

from __future__ import annotations

import pytest

from alice_gym.core.errors import MetricSpecError
from alice_gym.core.metrics import parse_metrics
from alice_gym.core.taxonomy import (
    ASPECTS,
    CLASS_TABLE,
    GRANULARITIES,
    class_aspects,
    classify,
    correspondence_class,
)

# Table 2 transcribed row by row from the report: (actions, states, effects, granularity, class).
TABLE_2 = """
- - - end 0
- - - coarse 1
- - - fine 2
- - effects end 3
- - effects coarse 4
- - effects fine 5
- states - end 6
- states - coarse 7
- states - fine 8
actions - - end 9
actions - - coarse 10
actions - - fine 11
- states effects end 12
- states effects coarse 13
- states effects fine 14
actions - effects end 15
actions - effects coarse 16
actions - effects fine 17
actions states - end 18
actions states - coarse 19
actions states - fine 20
actions states effects end 21
actions states effects coarse 22
actions states effects fine 23
"""


def table_rows():
    rows = []
    for line in TABLE_2.strip().splitlines():
        *cols, granularity, cls = line.split()
        rows.append((frozenset(c for c in cols if c != "-"), granularity, int(cls)))
    return rows


ROWS = table_rows()


def test_transcription_has_24_distinct_rows():
    assert len(ROWS) == 24
    assert [cls for _, _, cls in ROWS] == list(range(24))
    assert len({(a, g) for a, g, _ in ROWS}) == 24


@pytest.mark.parametrize("aspects,granularity,cls", ROWS)
def test_every_row_of_table_2(aspects, granularity, cls):
    assert correspondence_class(aspects, granularity) == cls
    assert correspondence_class(sorted(aspects, reverse=True), granularity) == cls
    assert class_aspects(cls) == (aspects, granularity)
    assert CLASS_TABLE[cls] == (aspects, granularity)


def test_round_trip_both_ways():
    for cls in range(24):
        assert correspondence_class(*class_aspects(cls)) == cls


def test_single_string_aspect_and_duplicates():
    assert correspondence_class("effects", "fine") == 5
    assert correspondence_class(["states", "states"], "end") == 6
    assert correspondence_class((), "coarse") == 1


def test_bad_aspect_lists_choices():
    with pytest.raises(MetricSpecError) as info:
        correspondence_class({"goals"}, "end")
    for a in ASPECTS:
        assert repr(a) in str(info.value)
    assert info.value.argument == "aspects"


@pytest.mark.parametrize("granularity", ["custom", "medium", "", None, "END"])
def test_bad_granularity_lists_choices(granularity):
    with pytest.raises(MetricSpecError) as info:
        correspondence_class({"effects"}, granularity)
    msg = str(info.value)
    for g in GRANULARITIES:
        assert repr(g) in msg
    assert info.value.argument == "granularity"


def test_custom_granularity_explained():
    with pytest.raises(MetricSpecError, match="not a class"):
        classify(parse_metrics("rotation", ("red",)), "custom")


@pytest.mark.parametrize("cls", [-1, 24, 2.0, "3", None, True])
def test_bad_class(cls):
    with pytest.raises(MetricSpecError):
        class_aspects(cls)


def test_classify_specs():
    objects = ("red", "green", "blue")
    effects = parse_metrics("red=relative_position,*=none", objects)
    nothing = parse_metrics("none", objects)
    for k, g in enumerate(GRANULARITIES):
        assert classify(effects, g) == 3 + k
        assert classify(nothing, g) == k
    with pytest.raises(MetricSpecError):
        classify("rotation", "end")  # type: ignore[arg-type]
