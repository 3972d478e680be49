"""The suite bench's executor stage through DDS: a move the executor stops is reported, and the
bench carries on (a loaded machine starves the arm; CI once timed out waiting for 'done')."""

import os
import signal
import time

from gnfactor_ros.bench.suite_dds import executor_through_dds


def test_a_move_stopped_by_a_stalled_arm_is_reported_and_the_bench_goes_on(tmp_path, dds_domain):
    def stall_the_arm(move, nodes):
        # Move 0 runs 2.7 s from home: the stall lands inside it even when the 'executing'
        # status reaches the bench late. 1.0 s without joint states: 4x stale_after_s.
        if move == 0:
            pid = nodes['xarm7_sim'].pid
            os.kill(pid, signal.SIGSTOP)
            try:
                time.sleep(1.0)
            finally:
                os.kill(pid, signal.SIGCONT)

    times, endings = executor_through_dds(2, domain_id=dds_domain, log_dir=tmp_path,
                                          while_executing=stall_the_arm)
    assert len(times) == 2 and all(0 < t < 30 for t in times)
    assert len(endings) == 3 and endings[0] == 'stopped:joint_states_stale', endings
    # The next moves plan from where the stalled arm halted and run.
    assert set(endings[1:]) <= {'done', 'stopped:joint_states_stale'}, endings


def test_the_idle_cpu_probe_reads_a_child_process_cpu_time():
    """bench suite's idle-CPU row reads /proc: a child that burns 0.5 s of CPU (its own
    process_time, whatever the load) and then sleeps shows about that much."""
    import subprocess
    import sys
    from gnfactor_ros.bench.suite_dds import _cpu_seconds
    child = subprocess.Popen([sys.executable, '-c', (
        'import time, sys\n'
        'while time.process_time() < 0.5: pass\n'
        'print("burnt", flush=True); time.sleep(30)')], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == 'burnt'
        assert 0.4 <= _cpu_seconds(child.pid) < 30.0      # /proc counts in clock ticks
    finally:
        child.kill()
        child.wait()
