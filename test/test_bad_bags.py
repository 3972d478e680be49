"""Bad bags (issue 13 item 8): each kind gives one line naming the bag and the problem, in the
reader, bag_play (logic and node), `gnfactor launch replay`, `gnfactor demo`, `gnfactor train`
and the dataset cache. A folder replay skips the bad one and plays the rest; training refuses.

Every bad bag is a copy of a shipped one, broken the way real ones break: cut off, emptied,
overwritten, a chunk damaged, metadata.yaml garbled, re-encoded or of another schema.
"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from gnfactor_ros.cli.launch import check_replay_bags
from gnfactor_ros.cli.main import main
from gnfactor_ros.core.action_coding import ActionCoder
from gnfactor_ros.data import messages, topics
from gnfactor_ros.data.bag_check import BadBag, check_bag, find_bags
from gnfactor_ros.data.bag_reader import load_episode, read_messages
from gnfactor_ros.data.bag_writer import BagWriter
from gnfactor_ros.launch.profiles import load_profile
from gnfactor_ros.launch.summary import format_summary
from gnfactor_ros.model.config import load_config
from gnfactor_ros.ros import qos
from gnfactor_ros.suite.bag_play_plan import BagPlayConfig, plan_playback
from gnfactor_ros.suite.bag_player import parse_status, Player
from gnfactor_ros.suite.health import Health
from gnfactor_ros.data.demo_steps import demo_episode
from gnfactor_ros.suite.monitor import ReplayScorer
from gnfactor_ros.core.params import load_node_config
from gnfactor_ros.data.protocol import BAG_PLAY_STATUS
from gnfactor_ros.training.cache import build_dataset, DatasetConfig
from ros_probe import private_domain_id, Probe, start_node, use_domain, wait_for

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / 'bags' / 'push_button_v02_s0002'          # the shortest shipped bag (3.8 s)
GNFACTOR = Path(sys.executable).with_name('gnfactor')
PLAYED = [topics.INSTRUCTION, topics.JOINT_STATES]      # joint states are in every chunk


def _mcap(bag: Path) -> Path:
    return bag / f'{BAG.name}.mcap'


def _cut(bag):
    data = _mcap(bag).read_bytes()
    _mcap(bag).write_bytes(data[:len(data) // 2])


def _damage_a_chunk(bag):
    data = bytearray(_mcap(bag).read_bytes())
    middle = len(data) // 2
    data[middle:middle + 4000] = bytes(4000)            # the summary at the end stays intact
    _mcap(bag).write_bytes(bytes(data))


def _edit_metadata(edit):
    def apply(bag):
        path = bag / 'metadata.yaml'
        meta = yaml.safe_load(path.read_text())
        edit(meta['rosbag2_bagfile_information'])
        path.write_text(yaml.safe_dump(meta))
    return apply


def _no_messages(bag):
    shutil.rmtree(bag)
    with BagWriter(bag) as writer:                       # a valid bag, closed without a message
        writer.add_topic(next(t for t in topics.cell_topics() if t.name == topics.INSTRUCTION))


# kind -> (how to break a copy of BAG, what the line says, found without reading messages)
KINDS = {
    'truncated': (_cut, 'truncated: push_button_v02_s0002.mcap', True),
    'zero_bytes': (lambda b: _mcap(b).write_bytes(b''),
                   'empty: push_button_v02_s0002.mcap has 0 bytes', True),
    'not_mcap': (lambda b: _mcap(b).write_bytes(b'PK\x03\x04 a zip, not a bag' * 100),
                 'not an mcap file', True),
    'no_messages': (_no_messages, 'empty: no messages', True),
    'damaged_chunk': (_damage_a_chunk, 'corrupt: ', False),
    'metadata_garbage': (lambda b: (b / 'metadata.yaml').write_text('{{{: [ : not yaml'),
                         'metadata.yaml is not valid YAML (line 1', True),
    'metadata_not_utf8': (lambda b: (b / 'metadata.yaml').write_bytes(
        b'rosbag2_bagfile_information: \xff\xfe\x80'), 'metadata.yaml is not UTF-8 (byte 0xff',
        True),
    'metadata_other_schema': (lambda b: (b / 'metadata.yaml').write_text('name: a bag\n'),
                              'missing key rosbag2_bagfile_information', True),
    'metadata_missing_key': (_edit_metadata(lambda m: m.pop('relative_file_paths')),
                             'missing key rosbag2_bagfile_information.relative_file_paths',
                             True),
    'metadata_wrong_type': (_edit_metadata(lambda m: m.update(message_count='many')),
                            "message_count is 'many', expected int", True),
    'metadata_lists_a_missing_file': (
        _edit_metadata(lambda m: m.update(relative_file_paths=['gone.mcap'])),
        "lists ['gone.mcap'], not in the folder", True),
    'no_metadata': (lambda b: (b / 'metadata.yaml').unlink(), 'no metadata.yaml', True),
}


def bad_bag(folder: Path, kind: str, name: str | None = None) -> Path:
    bag = folder / (name or kind)
    shutil.copytree(BAG, bag)
    KINDS[kind][0](bag)
    return bag


def assert_one_line(error: BadBag | str, bag: Path, problem: str) -> None:
    text = str(error)
    assert '\n' not in text.strip() and str(bag) in text and problem in text, text


# -- the reader --------------------------------------------------------------------------------
@pytest.mark.parametrize('kind', KINDS)
def test_the_reader_names_the_bag_and_the_problem(tmp_path, kind):
    bag = bad_bag(tmp_path, kind)
    _, problem, cheap = KINDS[kind]
    for read in (lambda: list(read_messages(bag)), lambda: load_episode(bag)):
        with pytest.raises(BadBag) as raised:
            read()
        assert_one_line(raised.value, bag, problem)
        assert isinstance(raised.value, ValueError)          # the CLIs' one-line errors
    if cheap:
        with pytest.raises(BadBag) as raised:
            check_bag(bag)
        assert_one_line(raised.value, bag, problem)
    else:
        check_bag(bag)            # a damaged chunk shows only while reading it


def test_a_bare_mcap_cut_off_is_named_and_the_good_bag_reads(tmp_path):
    bare = tmp_path / 'cut.mcap'
    bare.write_bytes(_mcap(BAG).read_bytes()[:5000])
    with pytest.raises(BadBag) as raised:
        list(read_messages(bare))
    assert_one_line(raised.value, bare, 'truncated: the file (5000 bytes)')
    check_bag(BAG)
    assert len(load_episode(BAG).stamps_ns) > 0


def test_a_folder_lists_a_bag_without_metadata_instead_of_leaving_it_out(tmp_path):
    (tmp_path / 'good').symlink_to(BAG)
    bad_bag(tmp_path, 'no_metadata', 'killed_recording')
    (tmp_path / 'notes').mkdir()
    assert [p.name for p in find_bags(tmp_path)] == ['good', 'killed_recording']


# -- replay: bag_play's logic ------------------------------------------------------------------
def _folder(tmp_path: Path, *kinds: str) -> Path:
    """good_0, then one bag per kind (bad_1_<kind>, ...), then good_<n>: sorted as listed."""
    folder = tmp_path / 'bags'
    folder.mkdir()
    (folder / 'a_good').symlink_to(BAG)
    for i, kind in enumerate(kinds):
        bad_bag(folder, kind, f'b{i}_{kind}')
    (folder / 'z_good').symlink_to(BAG)
    return folder


def _config(bag: Path) -> BagPlayConfig:
    return load_node_config(BagPlayConfig, 'bag_play', {
        'bag': str(bag), 'start_delay_s': 0.0, 'topics': PLAYED})


def test_a_folder_plays_its_good_bags_and_reports_the_bad_ones(tmp_path):
    folder = _folder(tmp_path, 'truncated', 'metadata_not_utf8', 'damaged_chunk')
    plan = plan_playback(_config(folder))
    # Found on opening: left out of the plan, each with its reason.
    assert [b.path.name for b in plan.bags] == ['a_good', 'b2_damaged_chunk', 'z_good']
    assert [e.path.name for e in plan.bad] == ['b0_truncated', 'b1_metadata_not_utf8']
    assert 'truncated' in str(plan.bad[0]) and 'not UTF-8' in str(plan.bad[1])
    # Found while playing: reported, counted, and the next bag plays.
    published, status, reports, health = [], [], [], Health('bag_play')
    player = Player(_config(folder), plan, lambda topic, raw: published.append(topic),
                    status=status.append,
                    health=health, wall_ns=lambda: 0, sleep=lambda s: False,
                    report=reports.append)
    assert player.run() is True
    played = [parse_status(m) for m in status]
    assert [Path(s['bag']).name for s in played if s['state'] == 'playing'] == [
        'a_good', 'b2_damaged_chunk', 'z_good']
    assert played[-1]['state'] == 'done'
    assert len(reports) == 1 and len(player.bad) == 1
    assert_one_line(reports[0], folder / 'b2_damaged_chunk', 'corrupt: ')
    assert health.counts['bags_bad'] == 1 and health.counts['bags_played'] == 2
    whole = sum(1 for _ in read_messages(BAG, set(PLAYED)))
    assert len(published) > 2 * whole                  # both good bags whole, plus a part


def test_one_bad_bag_or_a_folder_of_only_bad_ones_refuses(tmp_path):
    single = bad_bag(tmp_path, 'truncated')
    with pytest.raises(BadBag) as raised:
        plan_playback(_config(single))
    assert_one_line(raised.value, single, 'truncated')
    folder = tmp_path / 'all_bad'
    folder.mkdir()
    for kind in ('zero_bytes', 'metadata_garbage'):
        bad_bag(folder, kind)
    with pytest.raises(BadBag) as raised:
        plan_playback(_config(folder))
    text = str(raised.value)
    assert 'none of its 2 bags' in text and 'zero_bytes' in text and 'metadata_garbage' in text


def test_the_replay_monitor_matches_bags_by_path_and_lists_the_bad_ones():
    demo = demo_episode(BAG)
    bad = ('bag /x/b0_truncated: truncated: ...',)
    scorer = ReplayScorer([demo], ActionCoder(load_config('cpu').scene), bad=bad)
    # bag_play's index counts the bags it plays: the path says which demo it is.
    assert scorer.on_bag_status({'state': 'playing', 'index': 3, 'bag': '/x/other'}) == []
    (first,) = scorer.on_bag_status({'state': 'playing', 'index': 5, 'bag': str(BAG)})
    assert first.episode == 0 and first.step == 0
    summary = scorer.summary()
    assert summary['bad_bags'] == list(bad)
    text = format_summary({'profile': 'replay', 'replay': summary})
    assert 'bad bags skipped (1):' in text and bad[0] in text


def test_launch_checks_the_replay_bags_before_starting_nodes(tmp_path):
    folder = _folder(tmp_path, 'no_messages')
    lines = check_replay_bags(load_profile('replay', [f'bag_play.bag={folder}']))
    assert len(lines) == 1
    assert_one_line(lines[0], folder / 'b0_no_messages', 'empty: no messages')
    assert '2 of 3 bags play' in lines[0]


def test_launch_replay_of_a_bad_bag_is_one_line_and_starts_no_node(tmp_path):
    bag = bad_bag(tmp_path, 'metadata_other_schema')
    result = subprocess.run([str(GNFACTOR), 'launch', 'replay', '--bag', str(bag),
                             '--out', str(tmp_path / 'run'), '--timeout', '30'],
                            capture_output=True, text=True, env=dict(os.environ), timeout=180)
    assert result.returncode != 0
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and 'Traceback' not in result.stderr, result.stderr
    assert_one_line(lines[0], bag, 'missing key rosbag2_bagfile_information')
    assert 'started' not in result.stdout


# -- replay: the bag_play node over DDS --------------------------------------------------------
@pytest.mark.dds
def test_bag_play_node_skips_the_bad_bags_of_a_folder_and_plays_the_rest(tmp_path):
    folder = _folder(tmp_path, 'truncated', 'damaged_chunk')
    domain, log = private_domain_id(), tmp_path / 'log'
    use_domain(domain, log)
    probe, play = Probe(), None
    try:
        probe.subscribe(BAG_PLAY_STATUS, messages.STRING, qos.LATCHED)
        play = start_node('bag_play', domain, log, bag=str(folder), rate=10.0,
                          start_delay_s=5.0, topics=PLAYED)
        wait_for(lambda: probe.node.count_publishers(BAG_PLAY_STATUS) == 1, 20,
                 'bag_play status publisher', (play,))
        assert play.process.wait(60) == 0, play.output()
        wait_for(lambda: any(parse_status(m)['state'] == 'done'
                             for m in probe.messages(BAG_PLAY_STATUS)), 5, 'bag_play done')
    finally:
        probe.close()
        if play is not None:
            play.stop()
    output = play.output()
    assert f'skipping bag {folder / "b0_truncated"}: truncated' in output, output
    assert f'bag {folder / "b1_damaged_chunk"}: corrupt' in output, output
    assert 'Traceback' not in output, output
    assert '2 bad bag(s) skipped' in output, output
    played = [parse_status(m) for m in probe.messages(BAG_PLAY_STATUS)]
    assert {Path(s['bag']).name for s in played if s['state'] == 'playing'} >= {'a_good',
                                                                                'z_good'}
    whole = sum(1 for _ in read_messages(BAG, set(PLAYED)))
    assert played[-1]['messages'] > 2 * whole


# -- training and demo -------------------------------------------------------------------------
def test_the_dataset_refuses_a_folder_with_a_bad_bag_naming_it(tmp_path):
    folder = _folder(tmp_path, 'metadata_wrong_type')
    with pytest.raises(ValueError) as raised:
        build_dataset(folder, tmp_path / 'cache', DatasetConfig(), progress=False)
    assert_one_line(raised.value, folder / 'b0_metadata_wrong_type', 'message_count is')
    assert '1 of 3 bags cannot be read' in str(raised.value)
    assert not (tmp_path / 'cache' / 'manifest.json').exists()


def test_the_dataset_build_stops_at_a_chunk_that_will_not_read(tmp_path):
    bag = bad_bag(tmp_path, 'damaged_chunk')
    with pytest.raises(BadBag) as raised:
        build_dataset([bag], tmp_path / 'cache', DatasetConfig(), progress=False)
    assert_one_line(raised.value, bag, 'corrupt: ')
    assert not (tmp_path / 'cache' / 'manifest.json').exists()


def test_gnfactor_train_refuses_in_one_line_without_a_traceback(tmp_path):
    folder = _folder(tmp_path, 'zero_bytes')
    result = subprocess.run([str(GNFACTOR), 'train', '--bags', str(folder), '--out',
                             str(tmp_path / 'run'), '--steps', '1', '--no-progress'],
                            capture_output=True, text=True, env=dict(os.environ), timeout=300)
    assert result.returncode == 2, result.stderr[-3000:]
    assert 'Traceback' not in result.stderr, result.stderr
    errors = [line for line in result.stderr.splitlines() if 'error' in line]
    assert len(errors) == 1, result.stderr
    assert_one_line(errors[0], folder / 'b0_zero_bytes', 'empty: push_button_v02_s0002.mcap')
    assert not (tmp_path / 'run' / 'checkpoints').exists()


def test_gnfactor_demo_names_a_bad_bag_in_one_line(tmp_path, capsys):
    bag = bad_bag(tmp_path, 'truncated')
    assert main(['demo', '--bag', str(bag), '--steps', '1', '--out', str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith('gnfactor demo: error: ') and len(err.splitlines()) == 1, err
    assert_one_line(err, bag, 'truncated')
