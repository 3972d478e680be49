"""suite.estop.EstopFilter: each e-stop sample once, whichever subscriptions it came on."""

import pytest

from gnfactor_ros.suite.estop import APPLY, COPY, EstopFilter, EstopSample, STALE_RELEASE


def test_the_copies_of_a_sample_on_other_subscriptions_are_passed_once():
    f = EstopFilter()
    stop = EstopSample(True, 1_000, 1)
    assert [f.verdict(stop) for _ in range(3)] == [APPLY, COPY, COPY]
    release = EstopSample(False, 2_000, 2)
    assert [f.verdict(release) for _ in range(3)] == [APPLY, COPY, COPY]


def test_copies_out_of_order_across_subscriptions_never_undo_the_last_state():
    # Publisher: stop (t=1), release (t=2), stop (t=3). The reliable subscription delivers
    # all three first; the best-effort copies of the first two lag behind.
    f = EstopFilter()
    s1, r2, s3 = EstopSample(True, 1, 1), EstopSample(False, 2, 2), EstopSample(True, 3, 3)
    assert [f.verdict(s) for s in (s1, r2, s3)] == [APPLY, APPLY, APPLY]
    assert [f.verdict(s) for s in (s1, r2)] == [COPY, COPY]    # still stopped (s3 last)


def test_a_release_older_than_an_applied_stop_is_stale():
    # Two publishers: one released at t=5, delivered after the other's stop of t=7.
    f = EstopFilter()
    assert f.verdict(EstopSample(True, 7, 1)) == APPLY
    assert f.verdict(EstopSample(False, 5, 9)) == STALE_RELEASE
    assert f.last_stop_ns == 7
    assert f.verdict(EstopSample(False, 8, 2)) == APPLY         # a newer release works


def test_a_stop_is_applied_even_from_a_publisher_whose_clock_is_behind():
    f = EstopFilter()
    assert f.verdict(EstopSample(False, 100, 1)) == APPLY
    assert f.verdict(EstopSample(True, 50, 1)) == APPLY         # never judged by its clock


def test_a_sample_without_source_timestamp_is_applied_every_time():
    f = EstopFilter()
    unknown = EstopSample(True, 0, 0)
    assert [f.verdict(unknown) for _ in range(2)] == [APPLY, APPLY]


def test_memory_is_bounded():
    f = EstopFilter(memory=4)
    for t in range(1, 20):
        assert f.verdict(EstopSample(True, t, t)) == APPLY
    assert len(f._seen) == 4
    with pytest.raises(ValueError, match='memory=0'):
        EstopFilter(memory=0)
