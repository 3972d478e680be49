"""InputWatch: what a node waits for, said once it matters, throttled, and when it is over."""

import pytest

from gnfactor_ros.suite.waiting import Expected, InputWatch


def _watch():
    return InputWatch({'joints': Expected('joint states on /xarm/joint_states'),
                       'instruction': Expected('an instruction on /instruction', latched=True)},
                      100.0, after_s=5.0, every_s=15.0)


def test_nothing_is_said_before_after_s_then_every_missing_input_by_name():
    watch = _watch()
    assert watch.report(104.0) is None
    line = watch.report(105.0)
    assert line == ('waiting for joint states on /xarm/joint_states (none yet, 5 s); '
                    'an instruction on /instruction (none yet, 5 s)')


def test_repeats_are_throttled_and_the_end_of_the_wait_is_said_once():
    watch = _watch()
    assert watch.report(105.0).startswith('waiting for')
    assert [watch.report(t) for t in (106.0, 110.0, 119.9)] == [None, None, None]
    assert 'none yet, 20 s' in watch.report(120.0)
    watch.seen('joints', 121.0)
    watch.seen('instruction', 121.0)
    assert watch.report(121.5) == 'no longer waiting: every expected input is arriving'
    assert watch.report(122.0) is None


def test_a_stream_that_stops_is_missing_again_a_latched_input_is_not():
    watch = _watch()
    watch.seen('joints', 101.0)
    watch.seen('instruction', 101.0)
    assert watch.report(105.9) is None
    assert watch.report(106.0) == 'waiting for joint states on /xarm/joint_states (none for 5 s)'
    with pytest.raises(KeyError, match='camera'):
        watch.seen('camera', 106.0)


def test_subscriber_wait_goes_once_every_topic_is_listened_to_or_after_the_timeout():
    from gnfactor_ros.suite.waiting import SubscriberWait
    counts = {'/a': 0, '/b': 1}
    wait = SubscriberWait(('/a', '/b'), counts.get, 0.0, timeout_s=30.0, every_s=5.0)
    assert wait.poll(1.0) == (False, None)
    assert wait.poll(5.0) == (False, 'waiting for a subscriber on /a (5 s)')
    assert wait.poll(6.0) == (False, None)                  # said at most every 5 s
    counts['/a'] = 2
    go, line = wait.poll(7.5)
    assert go and line == 'every subscriber is there after 7.5 s (/a, /b)'
    counts['/a'] = 0                                         # once go, always go
    assert wait.poll(8.0) == (True, None) and wait.waited_s == 7.5
    never = SubscriberWait(('/a',), lambda t: 0, 0.0, timeout_s=30.0)
    assert never.poll(29.9)[0] is False
    assert never.poll(30.0) == (True, 'starting anyway after 30 s: no subscriber yet on /a')
    forever = SubscriberWait(('/a',), lambda t: 0, 0.0, timeout_s=0.0)
    assert forever.poll(1e6)[0] is False
    assert SubscriberWait((), lambda t: 0, 0.0, timeout_s=1.0).poll(0.0) == (True, None)
