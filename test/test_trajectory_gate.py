"""No stale trajectory runs: the gate's rules, and the kinematic stand-in applying them on an
injected clock (stalls, stops handled after the trajectory they cancel, future starts)."""

import numpy as np
import pytest

from gnfactor_ros.data import messages, topics
from gnfactor_ros.data import trajectory_messages as tm
from gnfactor_ros.motion.trajectory_gate import TrajectoryGate
from gnfactor_ros.sim.live import StandInArm, XArm7SimConfig
from gnfactor_ros.core.params import load_node_config
from gnfactor_ros.core.rejection import Rejected

MS = 1_000_000
T0 = 1_700_000_000 * 1_000_000_000           # a node clock in ns (ROS time)


@pytest.fixture(scope='module')
def plan(planner):
    home = planner.model.home
    start = planner.model.fk(home)
    result = planner.plan(home, start.position + [0.0, 0.25, -0.1], start.quaternion, True)
    assert result.ok and result.plan.duration > 1.0, result.message
    return result.plan


def gate():
    return TrajectoryGate(stale_after_s=0.25, max_start_ahead_s=1.0)


def test_a_start_older_than_the_tolerance_is_refused():
    g = gate()
    assert g.admit(T0, 0, T0 + 200 * MS).start_ns == T0 + 200 * MS     # late: from receipt
    verdict = g.admit(T0, 0, T0 + 300 * MS)
    assert verdict.cause == 'stale_trajectory' and '0.300 s after' in verdict.message
    # Stamp 0 is judged by when it was sent ...
    assert g.admit(0, T0, T0 + 2_000 * MS).cause == 'stale_trajectory'
    # ... and only without that, as on receipt.
    assert g.admit(0, 0, T0 + 2_000 * MS).start_ns == T0 + 2_000 * MS


def test_a_future_start_waits_up_to_a_bound():
    g = gate()
    assert g.admit(T0 + 500 * MS, 0, T0).start_ns == T0 + 500 * MS
    verdict = g.admit(T0 + 5_000 * MS, 0, T0)
    assert verdict.cause == 'start_too_far_ahead' and '5.000 s in the future' in verdict.message


def test_a_stop_wins_over_every_trajectory_started_before_it():
    g = gate()
    g.stop(T0 + 300 * MS, 0, T0 + 400 * MS)
    assert g.admit(T0 + 100 * MS, 0, T0 + 400 * MS).cause == 'superseded_by_stop'
    assert g.admit(T0 + 300 * MS, 0, T0 + 400 * MS).cause == 'superseded_by_stop'
    assert g.admit(T0 + 450 * MS, 0, T0 + 400 * MS).ok
    # Sent before the stop but stamped to start after it (the executor's lead): superseded.
    assert g.admit(T0 + 350 * MS, T0 + 290 * MS, T0 + 400 * MS).cause == 'superseded_by_stop'
    assert g.admit(T0 + 360 * MS, T0 + 310 * MS, T0 + 400 * MS).ok
    # A stop stamped in the future (another clock) counts from its receipt, no later.
    g.stop(T0 + 60_000 * MS, 0, T0 + 500 * MS)
    assert g.last_stop_ns == T0 + 500 * MS and g.admit(T0 + 550 * MS, 0, T0 + 500 * MS).ok


def test_a_gap_longer_than_the_tolerance_is_a_stall():
    g = gate()
    assert g.clock(T0) == 0.0 and g.clock(T0 + 10 * MS) == 0.0
    assert g.clock(T0 + 200 * MS) == 0.0
    assert g.clock(T0 + 3_200 * MS) == pytest.approx(3.0)
    assert g.clock(T0 + 3_100 * MS) == 0.0                  # a clock stepping back: no gap
    with pytest.raises(ValueError, match='stale_after_s=inf'):
        TrajectoryGate(stale_after_s=float('inf'), max_start_ahead_s=1.0)


def test_the_config_refuses_a_tolerance_that_switches_the_rule_off():
    for name, value in (('trajectory_stale_s', float('inf')), ('max_start_ahead_s', 0.0),
                        ('trajectory_stale_s', float('nan'))):
        with pytest.raises(ValueError, match=name):
            load_node_config(XArm7SimConfig, 'xarm7_sim', {name: value})


class Arm:
    """StandInArm on an injected node clock: ticks every 10 ms unless stalled."""

    def __init__(self, planner):
        self.stand_in = StandInArm(planner.config, finger_travel_m=0.04, start_ns=T0)
        self.now = T0
        self.tick()

    def tick(self, ms=10):
        self.now += ms * MS
        out = dict(self.stand_in.advance(self.now))
        return np.array(out[topics.JOINT_STATES].position)

    def run(self, seconds):
        for _ in range(int(seconds * 100)):
            q = self.tick()
        return q

    def send(self, msg, sent_ns=0):
        return self.stand_in.on_trajectory(msg, self.now, sent_ns)


def test_a_stall_mid_motion_halts_where_it_began_and_never_resumes(planner, plan):
    arm = Arm(planner)
    assert 'executing' in arm.send(tm.trajectory_msg(plan, arm.now))
    moving = arm.run(0.5)
    assert np.abs(moving - planner.model.home).max() > 1e-3
    # SIGSTOP for 3 s: the executor gave up meanwhile and sent a stop; on waking the timer
    # runs first (before the queued stop): the arm holds where the stall began ...
    woken = arm.tick(3_000)
    np.testing.assert_array_equal(woken, moving)
    assert 'stalled for 3.000 s' in arm.stand_in.take_notices()[0]
    assert 'stopped' in arm.send(tm.empty_trajectory(stamp_ns=arm.now - 2_700 * MS))
    # ... and stays there: the rest of the old plan is not run.
    np.testing.assert_array_equal(arm.run(plan.duration), moving)
    assert not arm.stand_in.take_notices()


def test_a_trajectory_queued_through_a_stall_is_refused_stale(planner, plan):
    arm = Arm(planner)
    sent = arm.now
    arm.now += 2_000 * MS                     # stalled before it read the trajectory
    for msg, sent_ns in ((tm.trajectory_msg(plan, sent), 0), (tm.trajectory_msg(plan), sent)):
        with pytest.raises(Rejected) as refused:
            arm.send(msg, sent_ns)
        assert refused.value.cause == 'stale_trajectory', refused.value
    np.testing.assert_array_equal(arm.run(0.5), planner.model.home)


def _stop(kind, arm, stamp_ns, off=0.0):
    """A stop as the stand-in may receive it: empty, or the JTC's hold at the arm's joints
    (`off` rad added to each: the sender's joint state was a little behind)."""
    if kind == 'empty':
        return tm.empty_trajectory(stamp_ns=stamp_ns)
    q = np.array(arm.stand_in.arm.state(arm.stand_in.arm.time).positions) + off
    return tm.hold_trajectory(topics.ARM_JOINTS, q, stamp_ns)


@pytest.mark.parametrize('kind', ['empty', 'hold'])
def test_a_stop_handled_before_the_older_trajectory_still_wins(planner, plan, kind):
    arm = Arm(planner)
    stamp = arm.now
    arm.send(_stop(kind, arm, stamp + 100 * MS))                 # reordered: stop first
    arm.tick(100)
    with pytest.raises(Rejected) as refused:
        arm.send(tm.trajectory_msg(plan, stamp))
    assert refused.value.cause == 'superseded_by_stop'
    np.testing.assert_array_equal(arm.run(0.3), planner.model.home)
    assert 'executing' in arm.send(tm.trajectory_msg(plan, arm.now))     # a new one runs


def test_a_future_stamp_starts_then_and_a_late_one_starts_on_receipt(planner, plan):
    arm = Arm(planner)
    arm.send(tm.trajectory_msg(plan, arm.now + 300 * MS))
    np.testing.assert_array_equal(arm.run(0.29), planner.model.home)
    assert np.abs(arm.run(0.2) - planner.model.home).max() > 1e-4
    late = Arm(planner)
    late.send(tm.trajectory_msg(plan, late.now - 200 * MS))      # within the tolerance
    state = late.stand_in.arm.state(late.stand_in.arm.time)
    # Not part-way into the plan: it starts where the arm is, at rest.
    np.testing.assert_array_equal(state.positions, planner.model.home)
    assert messages.stamp_ns(tm.trajectory_msg(plan, 5)) == 5


@pytest.mark.parametrize('kind', ['empty', 'hold'])
def test_a_stop_issued_before_the_running_trajectory_arrived_cancels_it(planner, plan, kind):
    # A short stall (within the tolerance) queues the trajectory and a stop issued after it;
    # the trajectory is handled first and starts, a tick runs, then the stop: it wins as if
    # handled first, the arm back where the trajectory found it.
    arm = Arm(planner)
    stamp = arm.now
    arm.now += 200 * MS
    assert 'executing' in arm.send(tm.trajectory_msg(plan, stamp))
    assert np.abs(arm.tick() - planner.model.home).max() > 0        # it moved a little
    assert 'cancelled' in arm.send(_stop(kind, arm, stamp + 100 * MS))
    np.testing.assert_array_equal(arm.run(0.5), planner.model.home)
    # A stop issued after the trajectory arrived halts it where it is, as always.
    arm.send(tm.trajectory_msg(plan, arm.now))
    moved = arm.run(0.3)
    assert 'stopped, holding' in arm.send(_stop(kind, arm, arm.now))
    np.testing.assert_array_equal(arm.run(0.3), moved)


def test_the_executors_hold_stamped_0_supersedes_an_earlier_queued_trajectory(planner, plan):
    # What the executor sends: the hold stamped 0, dated by its source timestamp. A trajectory
    # queued for a future start and sent before it never runs; one sent after it does.
    arm = Arm(planner)
    sent = arm.now
    assert 'executing' in arm.send(tm.trajectory_msg(plan, sent + 300 * MS), sent)
    arm.tick(20)
    assert 'stopped, holding' in arm.send(_stop('hold', arm, 0), arm.now - 5 * MS)
    np.testing.assert_array_equal(arm.run(0.6), planner.model.home)
    with pytest.raises(Rejected) as refused:      # delivered late, sent before the stop
        arm.send(tm.trajectory_msg(plan, arm.now), sent + 10 * MS)
    assert refused.value.cause == 'superseded_by_stop'
    assert 'executing' in arm.send(tm.trajectory_msg(plan, arm.now), arm.now)


@pytest.mark.parametrize('off', [0.01, 0.2])
def test_a_hold_a_bit_off_halts_where_the_arm_is(planner, plan, off):
    arm = Arm(planner)
    arm.send(tm.trajectory_msg(plan, arm.now))
    moved = arm.run(0.3)
    text = arm.send(_stop('hold', arm, 0, off=off), arm.now)
    assert 'stopped, holding' in text
    # Beyond the tolerance (0.05 rad) the text, logged by the node, says so.
    assert ('the hold point is 0.2000 rad' in text) == (off > 0.05), text
    np.testing.assert_array_equal(arm.run(0.3), moved)          # no jump to the point


def test_a_hold_is_never_refused_stale_or_during_an_emergency_stop(planner, plan):
    arm = Arm(planner)
    arm.send(tm.trajectory_msg(plan, arm.now))
    moved = arm.run(0.3)
    assert 'stopped' in arm.send(_stop('hold', arm, arm.now - 5_000 * MS))   # 5 s old
    np.testing.assert_array_equal(arm.run(0.3), moved)
    arm.stand_in.on_emergency_stop(True, arm.now)
    assert 'stopped' in arm.send(_stop('hold', arm, 0), arm.now)
