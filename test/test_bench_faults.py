"""`gnfactor bench faults`: a quick subset of the fault suite through the suite's own functions,
the table it prints, and the runner's handling of a case that hangs or breaks."""

import time

import pytest

from gnfactor_ros.bench import faults
from gnfactor_ros.bench.fault_case import fault, Fault, FaultEnv
from gnfactor_ros.cli.main import main

pytestmark = [pytest.mark.dds, pytest.mark.slow]   # node processes over DDS; minutes

# Cheap ones: the validators, node start-up refusals, a CLI refusal, and two cases on the
# shared motion rig (xarm7_sim + linear_motion_executor over DDS). The others (launcher
# signals, bags, the live cell) are what `gnfactor bench faults` runs; each has its own test.
QUICK = ('6', '3: a stop handled', '5: stand-in position', '8: bad bags', '7: unknown / non',
         'probe: malicious', '7: unknown -p', '9: sim record', '5: trajectory over the velocity',
         'probe: malformed keyframes')


@pytest.fixture(scope='module')
def quick_results(tmp_path_factory):
    cases = faults.select(faults.all_cases(), list(QUICK))
    assert len(cases) == len(QUICK)
    return faults.run_faults(cases, work=tmp_path_factory.mktemp('faults'))


def test_the_quick_cases_pass(quick_results):
    failed = [(r.case, r.observed) for r in quick_results if not r.passed]
    assert failed == []
    assert all(isinstance(r, Fault) and r.observed for r in quick_results)


def test_the_table_has_the_columns_and_the_count(quick_results):
    table = faults.markdown_table(quick_results)
    lines = table.splitlines()
    assert lines[0] == '| case | expected | observed | pass |'
    assert len(lines) == 2 + len(quick_results)
    assert all(line.endswith('| yes |') for line in lines[2:])
    assert faults.count_line(quick_results) == f'{len(QUICK)} of {len(QUICK)} pass'


def test_every_case_is_named_by_its_item_and_listed_once():
    cases = faults.all_cases()
    names = [c.case for c in cases]
    assert len(names) == len(set(names))
    items = [name.split(':')[0] for name in names]
    assert set(items) == set(faults.ORDER)                 # every item 1..12 and the probe's
    assert items == sorted(items, key=faults.ORDER.index)  # in the order
    assert [c.case.split(':')[0] for c in faults.select(cases, ['2'])] == ['2'] * 3
    with pytest.raises(ValueError, match='none matches'):
        faults.select(cases, ['no such fault'])


def test_a_hanging_case_times_out_and_its_node_is_stopped(tmp_path):
    started = []

    @fault('probe: hangs', 'never finishes', timeout_s=2.0)
    def hangs(env: FaultEnv):
        started.append(env.node('xarm7_sim', env.domain_id()))
        while True:
            time.sleep(0.1)

    @fault('probe: breaks', 'raises', timeout_s=10.0)
    def breaks(env: FaultEnv):
        raise RuntimeError('boom | with a pipe')
    hung, broke = faults.run_faults([hangs, breaks], work=tmp_path)
    assert not hung.passed and hung.observed.startswith('timed out after 2 s')
    assert started[0].poll() is not None                   # stopped with the case
    assert (broke.passed, broke.observed) == (False, 'RuntimeError: boom | with a pipe')
    assert 'boom \\| with a pipe' in faults.markdown_table([broke])


def test_faults_runs_alone(capsys):
    assert main(['bench', 'faults', 'voxelizer']) == 2
    assert '`faults` runs alone' in capsys.readouterr().err
