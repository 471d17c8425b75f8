"""The host merge of a member's starts run in several lanes (:mod:`jaxavoid.batch.ranges`):
whatever the cut into ranges and the order in which their lanes end, the result is the one of
the starts run one after the other."""

from __future__ import annotations

import pytest
from hypothesis import given, settings, strategies as st

from jaxavoid.batch import IterationPolicy
from jaxavoid.batch.ranges import StartRanges
from jaxavoid.errors import InvalidProblemError

# A start's outcome: (steps, ends the solve); the last start always ends it.
OUTCOMES = st.lists(st.tuples(st.integers(0, 400), st.booleans()), min_size=1, max_size=9)


def _sequential(outcomes):
    total = 0
    for k, (steps, ends) in enumerate(outcomes):
        total += steps
        if ends or k == len(outcomes) - 1:
            return total, k


def _run_range(outcomes, first, last):
    """What a lane running starts ``first``..``last`` reports: (start, iterations,
    start_iteration) when it is done."""
    steps = 0
    for k in range(first, last + 1):
        before = steps
        steps += outcomes[k][0]
        if outcomes[k][1] or k == len(outcomes) - 1:
            return k, steps, before
    return last + 1, steps, steps


@settings(max_examples=300, deadline=None)
@given(OUTCOMES, st.data())
def test_ranges_merge_into_the_sequential_result(outcomes, data):
    last_start = len(outcomes) - 1
    cuts = sorted(data.draw(st.sets(st.integers(1, max(last_start, 1)), max_size=last_start)))
    firsts = [0] + [c for c in cuts if c <= last_start]
    ranges = StartRanges(1, last_start)
    for first in firsts:
        ranges.begin(0, first)
    assert ranges.result(0) is None
    lasts = {first: ranges.last_of(0, first) for first in firsts}
    assert lasts[firsts[-1]] == last_start
    order = data.draw(st.permutations(firsts))
    expected_total, expected_start = _sequential(outcomes)
    for i, first in enumerate(order):
        start, iterations, start_iteration = _run_range(outcomes, first, lasts[first])
        ranges.end(0, first, start, iterations, start_iteration, lasts[first],
                   ("state", start) if start <= lasts[first] else None)
        got = ranges.result(0)
        # resolved exactly when every range up to the ending start has ended
        needed = [f for f in firsts if f <= expected_start]
        if set(needed) <= set(order[: i + 1]):
            assert got == (expected_total, ("state", expected_start))
        else:
            assert got is None


def test_a_dropped_range_is_taken_by_the_running_range_before_it():
    ranges = StartRanges(1, 5)
    for first in (0, 2, 4):
        ranges.begin(0, first)
    assert [ranges.last_of(0, f) for f in (0, 2, 4)] == [1, 3, 5]
    assert not ranges.droppable(0, 0) and ranges.droppable(0, 2) and ranges.droppable(0, 4)
    assert ranges.splittable(0) == 4
    ranges.drop(0, 4)
    assert ranges.last_of(0, 2) == 5 and ranges.splittable(0) == 2
    # once the range before has ended, a range is needed: nothing else would run its starts
    ranges.end(0, 0, 2, 30, 30, 1, None)
    assert not ranges.droppable(0, 2)
    ranges.end(0, 2, 3, 70, 25, 5, "converged at 3")
    assert ranges.result(0) == (100, "converged at 3")
    ranges.forget(0)
    assert ranges.firsts(0) == [] and ranges.splittable(0) is None


def test_the_speculation_threshold_is_checked():
    assert IterationPolicy().speculate_after is None
    assert IterationPolicy(speculate_after=0).speculate_after == 0
    for bad in (-1, 2.5, "40"):
        with pytest.raises(InvalidProblemError, match="policy.speculate_after"):
            IterationPolicy(speculate_after=bad)
