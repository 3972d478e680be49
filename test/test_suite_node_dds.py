"""SuiteNode over real DDS (with suite_monitor as the node): bad messages are counted on
/diagnostics and logged, the node keeps running, and Ctrl-C stops it cleanly."""

import numpy as np
import pytest
import yaml

from gnfactor_ros.data import messages
from gnfactor_ros.ros import qos
from gnfactor_ros.data import protocol
from gnfactor_ros.suite.health import DIAGNOSTIC_ARRAY, diagnostic_values
from ros_probe import Probe, start_node, wait_for

pytestmark = pytest.mark.dds       # starts node processes that talk over DDS


def _latest_values(probe):
    found = [diagnostic_values(m).get('gnfactor_ros: suite_monitor')
             for m in probe.messages(protocol.DIAGNOSTICS)]
    return next((v for v in reversed(found) if v), {})


def test_bad_messages_are_counted_and_the_node_carries_on(tmp_path, dds_domain):
    domain = dds_domain
    summary = tmp_path / 'summary.yaml'
    node = start_node('suite_monitor', domain, tmp_path, mode='live',
                      summary_path=str(summary))
    probe = Probe()
    try:
        probe.subscribe(protocol.DIAGNOSTICS, DIAGNOSTIC_ARRAY, qos.STATE)
        keyframes = probe.publisher(protocol.KEYFRAME, messages.JOINT_STATE, qos.STATE)
        status = probe.publisher(protocol.MOTION_STATUS, messages.STRING, qos.LATCHED)
        wait_for(lambda: probe.messages(protocol.DIAGNOSTICS), 30, 'first diagnostics', (node,))
        good = protocol.KeyframeCommand(0, 0, np.array([0.4, 0.0, 0.2]),
                                        np.array([1.0, 0, 0, 0]), True, False, probe.now_ns())
        bad = good.to_msg()
        bad.position[0] = float('nan')
        for _ in range(5):
            keyframes(bad)
        status(messages.string('not: [valid'))
        values = wait_for(lambda: (v := _latest_values(probe)).get('rejected.invalid') == '6'
                          and v, 20, '6 rejections on /diagnostics', (node,))
        assert 'rejected.invalid' in values
        keyframes(good.to_msg())
        wait_for(lambda: summary.is_file()
                 and yaml.safe_load(summary.read_text())['keyframes'] == 1, 10,
                 'the good keyframe counted after the bad ones', (node,))
        assert 'rejected [invalid]' in node.output()
        assert node.output().count('rejected [invalid]') < 6       # throttled
    finally:
        probe.close()
        code = node.stop()
    assert code == 0, node.output()
