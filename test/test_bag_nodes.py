"""bag_play and bag_record as real processes over DDS (a private domain per test)."""

import time
from pathlib import Path

import numpy as np
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosbags.rosbag2 import Reader
from rosbags.rosbag2.errors import ReaderError

from gnfactor_ros.cli.main import main
from gnfactor_ros.data import messages, topics
from gnfactor_ros.data.bag_reader import read_messages
from gnfactor_ros.ros import qos
from gnfactor_ros.suite.bag_player import parse_status
from gnfactor_ros.suite.health import DIAGNOSTIC_ARRAY, diagnostic_values
from gnfactor_ros.data.protocol import BAG_PLAY_STATUS, DIAGNOSTICS
from ros_probe import private_domain_id, Probe, start_node, use_domain, wait_for

pytestmark = pytest.mark.dds       # starts node processes that talk over DDS

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / 'bags' / 'push_button_v02_s0002'          # the shortest shipped bag (3.8 s)
FRONT = topics.color_topic('front')
INSTRUCTION = 'push the blue button'                 # the bag's latched /instruction
DEEP_BEST_EFFORT = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)


def raw_by_topic(path: Path) -> dict[str, list[tuple[int, bytes]]]:
    out: dict[str, list] = {}
    with Reader(path) as reader:
        for connection, log_time, raw in reader.messages():
            out.setdefault(connection.topic, []).append((log_time, raw))
    return out


def dds_padded(raw: bytes) -> bytes:
    """The CDR bytes as a subscriber receives them: Fast DDS pads every serialized payload
    with zeros to a multiple of 4 bytes (CDR leaves trailing alignment unspecified)."""
    return raw + b'\x00' * (-len(raw) % 4)


def matched_topics(probe: Probe) -> int:
    for msg in reversed(probe.messages(DIAGNOSTICS)):
        values = diagnostic_values(msg).get('gnfactor_ros: bag_record')
        if values is not None:
            return int(values.get('topics_with_publishers', 0))
    return 0


def states(probe: Probe) -> list[str]:
    return [parse_status(m)['state'] for m in probe.messages(BAG_PLAY_STATUS)]


def test_play_at_rate_2_is_recorded_byte_equal_in_time_and_latched(tmp_path):
    domain, log = private_domain_id(), tmp_path / 'log'
    use_domain(domain, log)
    output = tmp_path / 'recorded'
    record = start_node('bag_record', domain, log, output=str(output), all_cell_topics=True,
                        topics=[BAG_PLAY_STATUS])
    probe, play = Probe(), None
    try:
        probe.subscribe(BAG_PLAY_STATUS, messages.STRING, qos.LATCHED)
        probe.subscribe(DIAGNOSTICS, DIAGNOSTIC_ARRAY, qos.STATE)
        wait_for(lambda: 'recording into' in record.output(), 20, 'bag_record', (record,))
        # Relative name: resolved in the package's shared bags/. The first discovery between
        # two processes takes up to a few seconds here, so bag_play waits long enough and the
        # test checks that bag_record had matched all 19 topics before the first message.
        play = start_node('bag_play', domain, log, bag=BAG.name, rate=2.0, start_delay_s=5.0)
        wait_for(lambda: matched_topics(probe) == 19, 20, 'bag_record matching', (play, record))
        assert 'playing' not in states(probe), 'discovery took longer than start_delay_s'
        wait_for(lambda: 'playing' in states(probe), 20, 'bag_play playing', (play, record))
        time.sleep(0.3)             # /instruction went out once, at the bag's start
        probe.subscribe(topics.INSTRUCTION, messages.STRING, qos.LATCHED)
        wait_for(lambda: probe.messages(topics.INSTRUCTION), 5, 'latched /instruction')
        assert play.process.wait(20) == 0, play.output()
        assert record.stop() == 0, record.output()          # SIGINT, then a complete bag
    finally:
        probe.close()
        for process in (play, record):
            if process is not None:
                process.stop()
    assert probe.messages(topics.INSTRUCTION)[0].data == INSTRUCTION
    done = parse_status(probe.messages(BAG_PLAY_STATUS)[-1])
    played, recorded = raw_by_topic(BAG), raw_by_topic(output)
    assert states(probe) == ['playing', 'done']
    assert done['messages'] == sum(len(items) for items in played.values())
    status = recorded.pop(BAG_PLAY_STATUS)
    assert [parse_status(messages.deserialize(raw, messages.STRING))['state']
            for _, raw in status] == ['playing', 'done']
    assert sorted(recorded) == sorted(t for t in played if not t.startswith('/orbit_'))
    counts = {t: (len(items), len(played[t])) for t, items in recorded.items()}
    assert all(a == b for a, b in counts.values()), counts
    for topic, items in recorded.items():
        assert [raw for _, raw in items] == [dds_padded(raw) for _, raw in played[topic]], topic
    # Receive times follow the bag's log times at twice the speed. Robust statistics: on this
    # shared 2-core machine a process can stall for a moment, delaying a frame or two.
    bag_t = np.array([t for t, _ in played[FRONT]], dtype=np.float64) / 1e9   # (39,) s
    rec_t = np.array([t for t, _ in recorded[FRONT]], dtype=np.float64) / 1e9
    half = len(bag_t) // 2
    speed = np.median((bag_t[half:2 * half] - bag_t[:half])
                      / (rec_t[half:2 * half] - rec_t[:half]))
    # Each frame's offset from the bag's schedule at speed 2, around the typical offset (the
    # first frame alone may be late: it is not the reference).
    offset = rec_t - bag_t / 2.0
    error = offset - np.median(offset)
    assert abs(speed - 2.0) < 0.04, speed
    assert np.median(np.abs(error)) < 0.02, np.round(error * 1e3, 1)
    # The bag_record bag is a normal bag: the reader of the dataset reads it.
    assert sum(1 for _ in read_messages(output, {topics.JOINT_STATES})) == 381


def test_topic_selection_and_remap_then_exit_by_itself(tmp_path):
    domain, log = private_domain_id(), tmp_path / 'log'
    use_domain(domain, log)
    probe, play = Probe(), None
    try:
        for topic in (FRONT, '/replay/front', topics.JOINT_STATES):
            probe.subscribe(topic, messages.IMAGE if 'front' in topic else messages.JOINT_STATE,
                            DEEP_BEST_EFFORT)
        probe.subscribe(topics.INSTRUCTION, messages.STRING, qos.LATCHED)
        probe.subscribe(BAG_PLAY_STATUS, messages.STRING, qos.LATCHED)
        play = start_node('bag_play', domain, log, bag=str(BAG), rate=10.0, start_delay_s=5.0,
                          topics=[FRONT, topics.INSTRUCTION, topics.JOINT_STATES],
                          exclude_topics=[topics.JOINT_STATES],
                          remap=[f'{FRONT}:=/replay/front'])
        wait_for(lambda: probe.node.count_publishers('/replay/front') == 1
                 and probe.node.count_publishers(BAG_PLAY_STATUS) == 1, 20,
                 'bag_play publishers', (play,))
        assert 'playing' not in states(probe), 'discovery took longer than start_delay_s'
        publishers = {t: probe.node.count_publishers(t)
                      for t in (FRONT, '/replay/front', topics.JOINT_STATES, topics.INSTRUCTION)}
        assert play.process.wait(20) == 0, play.output()
        wait_for(lambda: 'done' in states(probe), 5, 'bag_play done')
    finally:
        probe.close()
        if play is not None:
            play.stop()
    assert publishers == {FRONT: 0, '/replay/front': 1, topics.JOINT_STATES: 0,
                          topics.INSTRUCTION: 1}
    assert probe.messages(FRONT) == [] and probe.messages(topics.JOINT_STATES) == []
    assert len(probe.messages('/replay/front')) > 30               # of 39, best effort
    assert [m.data for m in probe.messages(topics.INSTRUCTION)] == [INSTRUCTION]
    assert parse_status(probe.messages(BAG_PLAY_STATUS)[-1])['messages'] == 40


def test_missing_bag_and_used_output_exit_1_naming_the_path(tmp_path):
    domain, log = private_domain_id(), tmp_path / 'log'
    used = tmp_path / 'used'
    used.mkdir()
    (used / 'metadata.yaml').write_text('not ours')
    play = start_node('bag_play', domain, log, bag='/no/such/bag_folder_xyz')
    record = start_node('bag_record', domain, log, output=str(used), all_cell_topics=True)
    try:
        assert play.process.wait(20) == 1 and record.process.wait(20) == 1
    finally:
        play.stop()
        record.stop()
    assert '/no/such/bag_folder_xyz' in play.output()
    assert str(used) in record.output() and 'not an empty folder' in record.output()
    assert (used / 'metadata.yaml').read_text() == 'not ours'


def test_sigkilled_recording_keeps_its_flushed_chunks_after_reindex(tmp_path):
    """bag_record flushes a chunk about every 0.5 s: killed mid-stream, the bag is unreadable
    until `gnfactor bag reindex`, then holds a prefix of what was published that includes
    everything published a good while before the kill (a loose bound, not a timing test)."""
    domain, log = private_domain_id(), tmp_path / 'log'
    use_domain(domain, log)
    output = tmp_path / 'killed'
    record = start_node('bag_record', domain, log, output=str(output),
                        topics=[topics.JOINT_STATES])
    probe, sent = Probe(), []                  # (time.monotonic() at publish, index)
    try:
        probe.subscribe(DIAGNOSTICS, DIAGNOSTIC_ARRAY, qos.STATE)
        # Deep enough that DDS keeps every message for a recorder stalled by a busy machine.
        deep = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
        publish = probe.publisher(topics.JOINT_STATES, messages.JOINT_STATE, deep)
        wait_for(lambda: matched_topics(probe) == 1, 20, 'bag_record matching', (record,))
        wait_for(lambda: publish.publisher.get_subscription_count() == 1, 20, 'subscription')
        for index in range(200):               # about 4 s at 50 Hz; the index in the stamp
            publish(messages.joint_state(topics.ARM_JOINTS, np.zeros(7), None, index))
            sent.append((time.monotonic(), index))
            time.sleep(0.02)
        record.process.kill()                  # SIGKILL while messages are still arriving
        record.process.wait(10)
    finally:
        probe.close()
        record.stop()
    mcap = output / f'{output.name}.mcap'
    assert not (output / 'metadata.yaml').exists()
    with pytest.raises(ReaderError):
        Reader(mcap).open()                    # no summary, no footer
    assert main(['bag', 'reindex', str(output)]) == 0
    kept = [messages.stamp_ns(item.msg)
            for item in read_messages(output, {topics.JOINT_STATES})]
    assert kept == list(range(len(kept)))      # in order, none lost before the cut
    early = sum(1 for t, _ in sent if t < sent[-1][0] - 2.0)    # 2 s before the kill
    assert early <= len(kept) <= len(sent), (early, len(kept), len(sent))
