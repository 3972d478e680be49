"""Demo bags: rosbag2 + mcap that read back exactly, match msgs_doc/topics.md, decode with rclpy,
and whose frames give back the expert's keyframes under PerAct's keyframe discovery."""

import re
from pathlib import Path

import numpy as np
import pytest
import yaml
from rosbags.rosbag2 import Reader

from gnfactor_ros.cli.main import main
from gnfactor_ros.core.keyframes import discover_keyframes
from gnfactor_ros.core.rotation import quaternion_angular_distance
from gnfactor_ros.data import messages, topics
from gnfactor_ros.data.bag_reader import bag_topics, custom_data, load_episode, read_messages
from gnfactor_ros.data.bag_writer import BagWriter
from gnfactor_ros.motion.robot import XArm7Model
from gnfactor_ros.sim.demos import run_expert_episode

DOC = Path(__file__).resolve().parents[1] / 'msgs_doc' / 'topics.md'
DISCOVERY_TASKS = [('put_block_in_box', 3), ('turn_tap', 1), ('slide_block', 2)]


@pytest.fixture(scope='module')
def full_bag(cell, tmp_path_factory):
    """One push_button demo with every camera (orbit views included)."""
    path = tmp_path_factory.mktemp('bags') / 'push_button'
    result = run_expert_episode(cell, 'push_button', 4, 4, bag=path)
    assert result.success
    return path, result


@pytest.fixture(scope='module')
def demos(cell, tmp_path_factory):
    folder = tmp_path_factory.mktemp('demos')
    return [run_expert_episode(cell, task, variation, seed, bag=folder / task, orbit=False)
            for task, (variation, seed) in zip((t for t, _ in DISCOVERY_TASKS),
                                               ((1, 3), (1, 1), (2, 2)))]


def _documented_topics() -> dict[str, str]:
    rows = re.findall(r'^\| `(/[^`]+)` \| `([^`]+)` \|', DOC.read_text(), re.MULTILINE)
    expanded = {}
    for name, msgtype in rows:
        if '{00..18}' in name:
            for i in range(19):
                expanded[name.replace('{00..18}', f'{i:02d}')] = msgtype
        else:
            expanded[name] = msgtype
    return expanded


def test_topics_and_types_match_the_document(full_bag):
    path, _ = full_bag
    documented = _documented_topics()
    assert len(documented) == 18 + 3 * 19           # 18 topics + 3 per orbit view
    assert bag_topics(path) == documented
    in_code = {s.name: s.msgtype for s in topics.cell_topics()}
    assert set(in_code) <= set(documented)
    assert all(documented[name] == msgtype for name, msgtype in in_code.items())


def test_bag_is_rosbag2_mcap_with_metadata_and_under_10_mb(full_bag):
    path, result = full_bag
    meta = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9 and meta['storage_identifier'] == 'mcap'
    assert meta['custom_data']['task'] == 'push_button'
    assert meta['custom_data']['success'] == 'True'
    size = sum(f.stat().st_size for f in path.iterdir())
    assert size < 10e6
    qos = {t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles']
           for t in meta['topics_with_message_count']}
    assert 'transient_local' in str(qos[topics.INSTRUCTION])
    assert 'best_effort' in str(qos[topics.color_topic('front')])
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    assert counts[topics.color_topic('front')] == result.frames
    assert counts[topics.JOINT_STATES] == 10 * (result.frames - 1) + 1      # 100 Hz vs 10 Hz
    # Extra views at every rest frame (the first, each step's end) and where the arm arrives.
    assert len(result.keyframes) + 1 <= counts[topics.color_topic('orbit_07')] \
        <= 2 * len(result.keyframes) + 1


def test_written_messages_read_back_identically(tmp_path, cell):
    observation = cell.reset('open_drawer', 0, 0)
    front = cell.render('front', segmentation=True)
    camera = front.camera
    written = [
        (topics.color_topic('front'), messages.image(front.rgb, 'rgb8', 5, camera.frame_id)),
        (topics.depth_topic('front'), messages.image(
            np.arange(12, dtype=np.uint16).reshape(3, 4) * 1000, '16UC1', 5, camera.frame_id)),
        (topics.color_info_topic('front'), messages.camera_info(camera.intrinsics, 5,
                                                                camera.frame_id)),
        (topics.JOINT_STATES, messages.joint_state(topics.ARM_JOINTS,
                                                   observation.joint_positions, np.ones(7), 7)),
        (topics.INSTRUCTION, messages.string(observation.instruction)),
    ]
    specs = {s.name: s for s in topics.cell_topics()}
    front_topics = topics.camera_topics('front', depth=True, segmentation=False)
    specs.update({s.name: s for s in front_topics})
    with BagWriter(tmp_path / 'bag') as writer:
        for name, msg in written:
            writer.add_topic(specs[name])
            writer.write(name, msg, 10)
    back = list(read_messages(tmp_path / 'bag'))
    assert [m.topic for m in back] == [name for name, _ in written]
    for (name, msg), item in zip(written, back):
        assert messages.serialize(item.msg) == messages.serialize(msg), name
        assert item.log_time_ns == 10
    assert np.array_equal(messages.image_array(back[0].msg), front.rgb)
    assert back[4].msg.data == 'open the top drawer'


def test_rclpy_decodes_the_bag_messages(full_bag):
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import CameraInfo, Image, JointState
    path, _ = full_bag
    wanted = {topics.depth_topic('front'): Image,
              topics.color_info_topic('front'): CameraInfo, topics.JOINT_STATES: JointState}
    found = {}
    with Reader(path) as reader:
        connections = [c for c in reader.connections if c.topic in wanted]
        for connection, _, raw in reader.messages(connections=connections):
            found.setdefault(connection.topic, (raw, connection.msgtype))
    raw, msgtype = found[topics.depth_topic('front')]
    ours = messages.deserialize(raw, msgtype)
    theirs = deserialize_message(raw, Image)
    assert theirs.encoding == '16UC1' and theirs.header.frame_id == 'front_color_optical_frame'
    assert np.array_equal(messages.image_array(theirs), messages.image_array(ours))
    info = deserialize_message(found[topics.color_info_topic('front')][0], CameraInfo)
    assert info.k[2] == (info.width - 1) / 2
    joints = deserialize_message(found[topics.JOINT_STATES][0], JointState)
    assert list(joints.name) == list(topics.ARM_JOINTS)


def test_tcp_pose_topic_is_the_motion_cores_forward_kinematics(full_bag, cell):
    path, _ = full_bag
    model = XArm7Model(cell.motion_config)
    joints = [m.msg for m in read_messages(path, {topics.JOINT_STATES})]
    poses = [m.msg for m in read_messages(path, {topics.TCP_POSE})]
    assert len(joints) == len(poses)
    for joint, pose in list(zip(joints, poses))[::50]:
        assert messages.stamp_ns(joint) == messages.stamp_ns(pose)
        position, quaternion = messages.pose_arrays(pose)
        fk = model.fk(np.asarray(joint.position))
        assert np.linalg.norm(fk.position - position) < 1e-4
        assert quaternion_angular_distance(fk.quaternion, quaternion) < 1e-3


@pytest.mark.parametrize('index', range(len(DISCOVERY_TASKS)))
def test_keyframe_discovery_recovers_the_expert_keyframes(demos, cell, index):
    result = demos[index]
    assert result.success
    episode = load_episode(result.bag)
    assert episode.instruction == result.instruction
    found = discover_keyframes(episode.joint_velocities, episode.gripper_open)
    assert len(found) == len(result.keyframes)
    model = XArm7Model(cell.motion_config)
    for frame, expert in zip(found, result.keyframes):
        pose = model.fk(episode.joint_positions[frame])
        assert np.linalg.norm(pose.position - expert.position) < 0.01
        assert np.degrees(quaternion_angular_distance(pose.quaternion,
                                                      expert.quaternion_xyzw)) < 3.0
        assert bool(episode.gripper_open[frame]) == expert.gripper_open


def test_sim_record_command_writes_one_bag_per_episode(tmp_path, capsys):
    assert main(['sim', 'record', '--task', 'push_button', '--episodes', '2', '--out',
                 str(tmp_path), '--no-orbit', '--first-seed', '3']) == 0
    bags = sorted(p.name for p in tmp_path.iterdir())
    assert bags == ['push_button_v03_s0003', 'push_button_v04_s0004']
    assert all((tmp_path / b / 'metadata.yaml').is_file() for b in bags)
    assert '2/2 successful' in capsys.readouterr().out
    assert main(['sim', 'record', '--task', 'nope', '--episodes', '1', '--out',
                 str(tmp_path)]) == 2


def test_every_shipped_bag_is_a_successful_demo_with_discoverable_keyframes():
    shipped = sorted(p for p in (DOC.parents[1] / 'bags').iterdir() if p.is_dir())
    summaries = {p: yaml.safe_load(custom_data(p)['episode']) for p in shipped}
    assert len(shipped) >= 12 and len({s['task'] for s in summaries.values()}) >= 6
    assert all(s['success'] for s in summaries.values())
    assert sum(f.stat().st_size for p in shipped for f in p.iterdir()) < 60e6
    first_of_task = {s['task']: p for p, s in reversed(list(summaries.items()))}
    for path in first_of_task.values():            # one bag per task: reading all takes 15 s
        episode = load_episode(path)
        summary = summaries[path]
        assert episode.instruction == summary['instruction'], path.name
        found = discover_keyframes(episode.joint_velocities, episode.gripper_open)
        assert len(found) == len(summary['expert_keyframes']), path.name


def test_every_demo_step_of_the_shipped_bags_has_extra_views_at_its_observation_frame():
    """The field is supervised at the training samples' frames: each must have the views."""
    from gnfactor_ros.paths import share_dir
    from gnfactor_ros.data.demo_steps import demo_episode
    missing = []
    for bag in sorted(p for p in share_dir('bags').iterdir() if p.is_dir()):
        extra = {messages.stamp_ns(m.msg) for m in read_messages(
            bag, {topics.color_topic('orbit_00'), topics.segmentation_topic('left')})}
        missing += [(bag.name, k) for k, step in enumerate(demo_episode(bag).steps)
                    if step.observe_after_ns + 1 not in extra]
    assert missing == []


def test_sim_record_refuses_an_existing_bag_in_one_line_and_resumes(tmp_path, capsys):
    from gnfactor_ros.sim.demos import demo_paths
    first, unfinished, new = demo_paths('push_button', 3, tmp_path, first_seed=3)
    args = ['sim', 'record', '--task', 'push_button', '--out', str(tmp_path), '--no-orbit',
            '--first-seed', '3', '--episodes']
    assert main([*args, '1']) == 0
    recorded = {f.name: f.read_bytes() for f in first.iterdir()}
    capsys.readouterr()
    assert main([*args, '3']) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and 'Traceback' not in err
    assert str(first) in err and '--resume' in err
    assert sorted(tmp_path.iterdir()) == [first]                  # nothing recorded
    # A crash mid-episode leaves a bag folder with a partial .mcap and no metadata.yaml.
    unfinished.mkdir()
    (unfinished / f'{unfinished.name}.mcap').write_bytes(b'\x89MCAP0\r\n')
    assert main([*args, '3', '--resume']) == 0
    assert '3/3 successful (1 recorded before)' in capsys.readouterr().out
    assert {f.name: f.read_bytes() for f in first.iterdir()} == recorded   # kept as it was
    assert all((p / 'metadata.yaml').is_file() for p in (unfinished, new))
    assert load_episode(unfinished).instruction
