"""A bag whose writer was killed: flushed chunks survive, `gnfactor bag reindex` recovers them.

The file a killed process leaves is exactly the bytes it had handed to the OS, so copying the
.mcap of a writer that is still open (after a flush, before close) gives that file without
killing anything; test_bag_nodes kills a real bag_record.
"""

import shutil
from pathlib import Path

import pytest
import yaml
from rosbags.rosbag2 import Reader
from rosbags.rosbag2.errors import ReaderError

from gnfactor_ros.cli.main import main
from gnfactor_ros.data.bag_reader import custom_data
from gnfactor_ros.data.bag_reindex import reindex
from gnfactor_ros.data.bag_writer import BagWriter
from gnfactor_ros.data.topics import TopicSpec

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / 'bags' / 'push_button_v02_s0002'          # the shortest shipped bag (3.8 s)


def shipped_messages() -> tuple[list[TopicSpec], list[tuple[str, bytes, int]]]:
    with Reader(BAG) as reader:
        specs = [TopicSpec(c.topic, c.msgtype, c.ext.offered_qos_profiles[0])
                 for c in reader.connections]
        items = [(c.topic, raw, t) for c, t, raw in reader.messages()]
    return specs, items


def killed_copy(writer: BagWriter, folder: Path) -> Path:
    """The bag folder a SIGKILL would leave now: the .mcap as far as written, no metadata."""
    folder.mkdir()
    shutil.copy(writer.path / f'{writer.path.name}.mcap', folder / f'{folder.name}.mcap')
    return folder


def read_all(path: Path) -> list[tuple[str, bytes, int]]:
    with Reader(path) as reader:
        return [(c.topic, raw, t) for c, t, raw in reader.messages()]


def test_flushed_messages_survive_and_reindex_makes_the_bag_readable(tmp_path):
    specs, items = shipped_messages()
    half = len(items) // 2
    writer = BagWriter(tmp_path / 'live')
    for spec in specs:
        writer.add_topic(spec)
    for item in items[:half]:
        writer.write_raw(*item)
    writer.flush()
    for item in items[half:]:          # not flushed: at most whole 1 MiB chunks of these
        writer.write_raw(*item)
    crashed = killed_copy(writer, tmp_path / 'crashed')
    writer.close()
    with (crashed / 'crashed.mcap').open('ab') as mcap:
        mcap.write(b'\x06' + (10 ** 6).to_bytes(8, 'little') + b'half a chunk')
    with pytest.raises(ReaderError):
        Reader(crashed / 'crashed.mcap').open()          # no summary, no footer

    report = reindex(crashed)
    assert report.cut_at is not None and report.cut_at < report.size
    recovered = read_all(crashed)
    assert half <= len(recovered) < len(items)
    assert recovered == items[:len(recovered)]         # a prefix, byte for byte
    assert report.messages == len(recovered)
    meta = yaml.safe_load((crashed / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['message_count'] == len(recovered)
    assert meta['relative_file_paths'] == ['crashed.mcap']
    assert sorted(crashed.iterdir()) == [crashed / 'crashed.mcap', crashed / 'metadata.yaml']
    with Reader(crashed) as reader:
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
    assert all(qos[s.name] == [s.qos] for s in specs if s.name in qos)


def test_reindex_of_an_intact_bag_keeps_everything(tmp_path):
    copy = shutil.copytree(BAG, tmp_path / BAG.name)
    report = reindex(copy)
    assert report.cut_at is None and report.skipped == {}
    assert read_all(copy) == read_all(BAG)
    assert custom_data(copy) == custom_data(BAG)


def test_reindex_command_reports_one_line_and_refuses_what_is_not_a_bag(tmp_path, capsys):
    copy = shutil.copytree(BAG, tmp_path / 'bag')
    assert main(['bag', 'reindex', str(copy)]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f'reindexed {copy}: kept {len(read_all(BAG))} messages')
    assert main(['bag', 'reindex', str(tmp_path / 'nothing')]) == 2
    (tmp_path / 'two').mkdir()
    for name in ('a.mcap', 'b.mcap'):
        (tmp_path / 'two' / name).write_bytes(b'')
    assert main(['bag', 'reindex', str(tmp_path / 'two')]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and 'nothing' in err[0] and '2 .mcap files' in err[1]
