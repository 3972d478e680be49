"""bag_play / bag_record logic without ROS: schedule, topics, remaps, restamping, recording."""

import copy
from pathlib import Path

import numpy as np
import pytest
from rosbags.interfaces import QosDurability, QosReliability
from rosbags.rosbag2 import Reader

from gnfactor_ros.core.camera import CameraIntrinsics
from gnfactor_ros.data import messages, topics
from gnfactor_ros.data.bag_reader import read_messages
from gnfactor_ros.data.calibration import Calibration
from gnfactor_ros.sim.camera_load_bag import write_camera_load_bag
from gnfactor_ros.suite.bag_play_plan import (BagPlayConfig, bag_info, bag_sequence,
                                              HEADER_TYPES, parse_remaps, plan_playback,
                                              PlaySchedule, resolve_bag, restamp_cdr,
                                              select_topics)
from gnfactor_ros.suite.bag_player import parse_status, Player
from gnfactor_ros.suite.bag_record import (BagRecordConfig, contract_spec, prepare_output,
                                           record_topics, Recorder, subscription_qos)
from gnfactor_ros.suite.health import Health
from gnfactor_ros.core.params import load_node_config

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / 'bags' / 'push_button_v02_s0002'          # the shortest shipped bag (3.8 s)
FRONT = topics.color_topic('front')
NS = 1_000_000_000


class FakeClock:
    """A monotonic clock that only moves when the player sleeps (or a test says so)."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> bool:
        self.now += seconds
        return False                          # never stopped


def play_config(**overrides) -> BagPlayConfig:
    values = {'bag': str(BAG), 'start_delay_s': 0.0, **overrides}
    return load_node_config(BagPlayConfig, 'bag_play', values)


def run_player(config: BagPlayConfig, *, publish_cost_s: float = 0.0, wall_ns=lambda: 0,
               subscribers=None, clock=None, said=None):
    clock, health, published, status = clock or FakeClock(), Health('bag_play'), [], []

    def publish(topic, raw):
        published.append((clock(), topic, raw))
        clock.now += publish_cost_s
    player = Player(config, plan_playback(config), publish, status=status.append,
                    health=health, wall_ns=wall_ns, clock=clock, sleep=clock.sleep,
                    subscribers=subscribers, say=(said if said is not None else []).append)
    start = clock()
    assert player.run() is True
    return start, published, [parse_status(m) for m in status], health


# -- schedule --------------------------------------------------------------------------------
def test_schedule_divides_bag_time_by_the_rate():
    clock = FakeClock()
    schedule = PlaySchedule(5 * NS, 2.0, clock=clock)
    assert schedule.due(5 * NS) == 100.0 and schedule.due(6 * NS) == 100.5
    clock.now = 100.2
    assert schedule.wait_s(6 * NS) == pytest.approx(0.3)
    clock.now = 101.0
    assert schedule.wait_s(6 * NS) == pytest.approx(-0.5)        # late by half a second


def test_player_publishes_every_message_at_its_due_time():
    config = play_config(rate=4.0, topics=[FRONT, topics.INSTRUCTION, topics.JOINT_STATES])
    start, published, status, health = run_player(config)
    bag = [(m.topic, m.log_time_ns) for m in read_messages(BAG, set(config.topics))]
    assert [p[1] for p in published] == [t for t, _ in bag]
    t0 = bag_info(BAG).start_ns
    expected = [start + (log - t0) / NS / 4.0 for _, log in bag]
    np.testing.assert_allclose([p[0] for p in published], expected, atol=1e-9)
    assert health.stats('lateness').p95_ms == pytest.approx(0.0, abs=1e-6)
    assert [s['state'] for s in status] == ['playing', 'done']
    assert status[-1]['messages'] == len(bag) and status[-1]['count'] == 1


def test_playback_starts_once_the_subscribers_are_there_then_the_start_delay():
    from gnfactor_ros.suite.waiting import SubscriberWait
    clock, said = FakeClock(), []
    # The policy subscribes /instruction 3 s after bag_play starts (its model loaded).
    count = {'/instruction': lambda: int(clock() >= 103.0), FRONT: lambda: 1}
    wait = SubscriberWait(('/instruction', FRONT), lambda t: count[t](), clock(), timeout_s=60)
    config = play_config(start_delay_s=0.5, wait_for_subscribers=['/instruction', FRONT])
    start, published, _, health = run_player(config, subscribers=wait, clock=clock, said=said)
    assert published[0][0] >= 103.5                    # ready at 103, then the 0.5 s delay
    assert published[0][0] < 103.5 + 0.1                # ... and not much later
    assert said == [f'every subscriber is there after 3.0 s (/instruction, {FRONT})']
    assert health.info['waited_for_subscribers_s'] == '3.0'
    # Nobody ever listens: it plays anyway after ready_timeout_s, naming the topic.
    clock, said = FakeClock(), []
    wait = SubscriberWait(('/instruction',), lambda t: 0, clock(), timeout_s=7.0)
    _, published, _, _ = run_player(play_config(wait_for_subscribers=['/instruction']),
                                    subscribers=wait, clock=clock, said=said)
    assert published[0][0] >= 107.0
    assert said[0].startswith('waiting for a subscriber on /instruction (5 s)')
    assert said[-1] == 'starting anyway after 7 s: no subscriber yet on /instruction'
    with pytest.raises(ValueError, match=r"wait_for_subscribers \['/moon'\]: not among the "
                                         'topics it plays'):
        plan_playback(play_config(wait_for_subscribers=['/moon']))
    # Its own status topic is waited on too (suite_monitor subscribes it once it is ready).
    assert plan_playback(play_config(wait_for_subscribers=['/bag_play/status'])).outputs


def test_a_slow_publisher_skips_nothing_and_counts_lateness():
    config = play_config(rate=1.0, topics=[topics.JOINT_STATES])
    _, published, _, health = run_player(config, publish_cost_s=0.02)   # 50 Hz < 100 Hz
    count = sum(1 for _ in read_messages(BAG, {topics.JOINT_STATES}))
    assert len(published) == health.counts['messages_published'] == count == 381
    assert health.stats('lateness').p95_ms > 1000.0          # 381 * 10 ms behind by the end


def test_player_restamps_header_stamps_by_the_play_start_offset():
    t0 = bag_info(BAG).start_ns
    config = play_config(rate=8.0, restamp=True, topics=[FRONT, topics.INSTRUCTION])
    _, published, status, _ = run_player(config, wall_ns=lambda: t0 + 7 * NS)
    assert status[0]['offset_ns'] == 7 * NS
    original = {m.topic: m for m in read_messages(BAG, {FRONT, topics.INSTRUCTION})}
    last = {topic: raw for _, topic, raw in published}
    image = messages.deserialize(last[FRONT], messages.IMAGE)
    # At rate 8 the stamps are squeezed like the playback: 8x closer to the bag's start.
    bag_time = messages.stamp_ns(original[FRONT].msg) - t0
    assert status[0]['bag_start_ns'] == t0 and status[0]['rate'] == 8.0
    assert messages.stamp_ns(image) == t0 + 7 * NS + round(bag_time / 8)
    assert last[topics.INSTRUCTION] == messages.serialize(original[topics.INSTRUCTION].msg)


# -- topics and remaps -----------------------------------------------------------------------
def test_remaps_parse_and_bad_entries_are_named():
    assert parse_remaps(['/a:=/b', ' /c := /d ']) == {'/a': '/b', '/c': '/d'}
    for bad in ('/a', ':=/b', '/a:=', '/a:=/b:=/c', '/a b:=/c', '/a:=/9x'):
        with pytest.raises(ValueError, match='remap') as error:
            parse_remaps([bad])
        assert repr(bad) in str(error.value)
    with pytest.raises(ValueError, match='twice'):
        parse_remaps(['/a:=/b', '/a:=/c'])
    with pytest.raises(ValueError, match='two topics'):
        parse_remaps(['/a:=/c', '/b:=/c'])
    with pytest.raises(ValueError, match="'/front'"):
        play_config(remap=['/front'])


def test_config_values_are_checked():
    assert play_config().rate == 1.0 and play_config().exit_when_done
    with pytest.raises(ValueError, match='rate=0.0'):
        play_config(rate=0)
    with pytest.raises(ValueError, match='start_delay_s=-1.0'):
        play_config(start_delay_s=-1)


def test_topic_selection_and_remap_plan():
    assert select_topics(['/a', '/b', '/c'], ['/c', '/a'], ['/c']) == ['/a']
    assert select_topics(['/a', '/b'], [], ['/b']) == ['/a']
    plan = plan_playback(play_config(topics=[FRONT, topics.INSTRUCTION],
                                     remap=[f'{FRONT}:=/replay/front']))
    assert plan.sources == {topics.INSTRUCTION: topics.INSTRUCTION, FRONT: '/replay/front'}
    assert plan.outputs[topics.INSTRUCTION].qos.durability == QosDurability.TRANSIENT_LOCAL
    assert plan.outputs['/replay/front'].qos.reliability == QosReliability.BEST_EFFORT
    every = plan_playback(play_config(exclude_topics=[FRONT]))
    assert FRONT not in every.sources and len(every.sources) == len(bag_info(BAG).topics) - 1
    with pytest.raises(ValueError, match='/not/there'):
        plan_playback(play_config(topics=['/not/there']))
    with pytest.raises(ValueError, match='collides'):
        plan_playback(play_config(remap=[f'{FRONT}:={topics.INSTRUCTION}']))


# -- bags ------------------------------------------------------------------------------------
def test_folder_of_bags_plays_in_sorted_order(tmp_path):
    for name in ('ep_2', 'ep_0', 'ep_1'):
        (tmp_path / name).symlink_to(BAG)
    (tmp_path / 'notes.txt').write_text('not a bag')
    (tmp_path / 'empty').mkdir()
    (tmp_path / 'ep_3.mcap').symlink_to(BAG / f'{BAG.name}.mcap')
    assert [p.name for p in bag_sequence(tmp_path)] == ['ep_0', 'ep_1', 'ep_2', 'ep_3.mcap']
    assert bag_sequence(BAG) == [BAG]
    with pytest.raises(FileNotFoundError, match='empty'):
        bag_sequence(tmp_path / 'empty')
    config = play_config(bag=str(tmp_path), rate=50.0, topics=[topics.INSTRUCTION])
    _, published, status, _ = run_player(config)
    assert len(published) == 4
    assert [s['index'] for s in status] == [0, 1, 2, 3, 3]
    assert [Path(s['bag']).name for s in status[:4]] == ['ep_0', 'ep_1', 'ep_2', 'ep_3.mcap']


def test_bag_paths_resolve_against_cwd_then_the_shared_bags(tmp_path):
    assert resolve_bag(BAG.name, cwd=tmp_path) == BAG.resolve()
    assert resolve_bag(f'bags/{BAG.name}', cwd=tmp_path) == BAG.resolve()
    (tmp_path / BAG.name).mkdir()
    assert resolve_bag(BAG.name, cwd=tmp_path) == (tmp_path / BAG.name).resolve()
    with pytest.raises(FileNotFoundError, match='no_such_bag'):
        resolve_bag('no_such_bag', cwd=tmp_path)


# -- restamping ------------------------------------------------------------------------------
def shifted(msg, offset_ns):
    out = copy.deepcopy(msg)
    out.header = messages.header(messages.stamp_ns(msg) + offset_ns, msg.header.frame_id)
    return out


STAMP = 1_700_000_001 * NS + 999_999_990          # a nanosecond carry when shifted up
SAMPLES = {
    messages.IMAGE: messages.image(np.arange(24, dtype=np.uint8).reshape(2, 4, 3), 'rgb8',
                                   STAMP, 'front_color_optical_frame'),
    messages.CAMERA_INFO: messages.camera_info(
        CameraIntrinsics(width=64, height=48, fx=50.0, fy=50.0, cx=31.5, cy=23.5), STAMP, 'f'),
    messages.JOINT_STATE: messages.joint_state(('a', 'b'), np.array([0.1, 0.2]), None, STAMP),
    messages.POSE_STAMPED: messages.pose_stamped(np.ones(3), np.array([0, 0, 0, 1.0]), STAMP,
                                                 'base'),
}


@pytest.mark.parametrize('msgtype', sorted(SAMPLES))
@pytest.mark.parametrize('offset_ns', [25, -3 * NS - 7, 123_456_789_012_345])
def test_restamp_patch_equals_reserialization(msgtype, offset_ns):
    msg = SAMPLES[msgtype]
    assert msgtype in HEADER_TYPES
    for little in (True, False):
        raw = bytes(messages.TYPESTORE.serialize_cdr(msg, msgtype, little_endian=little))
        want = bytes(messages.TYPESTORE.serialize_cdr(shifted(msg, offset_ns), msgtype,
                                                      little_endian=little))
        assert restamp_cdr(raw, offset_ns) == want != raw


def test_restamp_leaves_strings_and_unset_stamps_alone():
    assert messages.STRING not in HEADER_TYPES and 'std_msgs/msg/Header' not in HEADER_TYPES
    unset = messages.serialize(messages.joint_state(('a',), np.zeros(1), None, 0))
    assert restamp_cdr(unset, 5 * NS) == unset


def test_restamp_of_a_whole_shipped_bag_equals_reserialization():
    offset = 11 * NS + 5
    with Reader(BAG) as reader:
        for connection, _, raw in reader.messages():
            if connection.msgtype in HEADER_TYPES:
                msg = messages.deserialize(raw, connection.msgtype)
                assert restamp_cdr(raw, offset) == messages.serialize(shifted(msg, offset))


# -- bag_record ------------------------------------------------------------------------------
def test_record_config_topics_and_qos(tmp_path):
    with pytest.raises(ValueError, match='expected topics'):
        BagRecordConfig(output='x', topics=(), all_cell_topics=False)
    with pytest.raises(ValueError, match="'relative'"):
        BagRecordConfig(output='x', topics=('relative',), all_cell_topics=False)
    names = record_topics(BagRecordConfig(output='x', topics=('/extra', topics.INSTRUCTION),
                                          all_cell_topics=True))
    assert names[-1] == '/extra' and names.count(topics.INSTRUCTION) == 1
    assert {topics.depth_topic('front'), topics.color_topic('right'), topics.CALIBRATION} \
        <= set(names)
    assert contract_spec('/orbit_04/color/camera_info').msgtype == messages.CAMERA_INFO
    assert contract_spec('/gnfactor/keyframe') is None
    latched = subscription_qos([topics.LATCHED_QOS])
    assert (latched.reliability, latched.durability, latched.depth) == (
        QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, 100)
    mixed = subscription_qos([topics.LATCHED_QOS, topics.SENSOR_QOS])
    assert (mixed.reliability, mixed.durability) == (QosReliability.BEST_EFFORT,
                                                     QosDurability.VOLATILE)
    (tmp_path / 'full').mkdir()
    (tmp_path / 'full' / 'metadata.yaml').write_text('x')
    with pytest.raises(ValueError, match='not an empty folder'):
        prepare_output('full', cwd=tmp_path)
    (tmp_path / 'empty').mkdir()
    assert prepare_output('empty', cwd=tmp_path) == tmp_path / 'empty'
    assert not (tmp_path / 'empty').exists()


def test_recorder_writes_raw_bytes_with_their_qos(tmp_path):
    wanted = {FRONT, topics.INSTRUCTION, topics.TCP_POSE}
    recorder = Recorder(tmp_path / 'rec')
    for name in (*wanted, topics.CALIBRATION):                   # calibration never arrives
        recorder.declare(contract_spec(name))
    with Reader(BAG) as reader:
        source = [(c.topic, raw, t) for c, t, raw in reader.messages() if c.topic in wanted]
    assert all(recorder.offer(*item) for item in source)
    assert not recorder.offer('/undeclared', b'x', 0)
    assert sum(recorder.close().values()) == len(source)
    with Reader(tmp_path / 'rec') as reader:
        qos = {c.topic: c.ext.offered_qos_profiles[0] for c in reader.connections}
        assert sorted(qos) == sorted(wanted)
        assert qos[topics.INSTRUCTION].durability == QosDurability.TRANSIENT_LOCAL
        assert [(c.topic, raw, t) for c, t, raw in reader.messages()] == source


def test_camera_load_bag_is_readable_at_its_size_and_rate(tmp_path):
    path = write_camera_load_bag(tmp_path / 'load', seconds=0.2, hz=30.0, width=640,
                                 height=480)
    items = list(read_messages(path))
    by_topic = {}
    for item in items:
        by_topic.setdefault(item.topic, []).append(item)
    cameras = [topics.color_topic(c) for c in ('front', 'left', 'right')]
    assert sorted(by_topic) == sorted([*cameras, topics.color_info_topic('front'),
                                       topics.color_info_topic('left'),
                                       topics.color_info_topic('right'),
                                       topics.depth_topic('front'),
                                       topics.depth_info_topic('front'),
                                       topics.INSTRUCTION, topics.CALIBRATION])
    for topic in [*cameras, topics.depth_topic('front')]:
        frames = by_topic[topic]
        assert len(frames) == 6
        assert {(f.msg.width, f.msg.height) for f in frames} == {(640, 480)}
        np.testing.assert_allclose(np.diff([f.log_time_ns for f in frames]), 1e9 / 30, atol=1)
    depth = messages.image_array(by_topic[topics.depth_topic('front')][0].msg)
    assert depth.dtype == np.uint16 and 500 < np.median(depth) < 3000
    calibration = Calibration.from_yaml(by_topic[topics.CALIBRATION][0].msg.data)
    assert sorted(calibration.cameras) == ['front', 'left', 'right']
    info = by_topic[topics.color_info_topic('left')][0].msg
    np.testing.assert_allclose(calibration.cameras['left'].intrinsics.matrix.reshape(-1), info.k)
    with Reader(path) as reader:
        latched = {c.topic for c in reader.connections
                   if c.ext.offered_qos_profiles[0].durability == QosDurability.TRANSIENT_LOCAL}
    assert latched == {topics.INSTRUCTION, topics.CALIBRATION}


def test_restamp_at_half_rate_spreads_stamps_like_the_playback():
    """At rate 0.5 a message 1 s into the bag is published 2 s after the start: its stamp too."""
    from gnfactor_ros.suite.bag_play_plan import played_stamp
    start, offset = 1_700_000_000 * NS, 97 * NS
    image = messages.image(np.zeros((2, 2, 3), np.uint8), 'rgb8', start + NS, 'f')
    raw = restamp_cdr(messages.serialize(image), offset, bag_start_ns=start, rate=0.5)
    assert messages.stamp_ns(messages.deserialize(raw, messages.IMAGE)) == start + offset + 2 * NS
    assert played_stamp(start + NS, offset, bag_start_ns=start, rate=0.5) == \
        start + offset + 2 * NS
    assert played_stamp(start + NS, offset, bag_start_ns=start) == start + offset + NS
