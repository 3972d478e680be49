"""Atomic writes: the target is the old file or the whole new one, never half of one."""

import pytest

from gnfactor_ros.core.atomic import atomic_copy, atomic_write, atomic_write_text


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / 'sub' / 'manifest.json'
    atomic_write_text(target, 'old')

    def half_then_crash(f):
        f.write(b'half of the new')
        raise OSError('disk full')

    with pytest.raises(OSError, match='disk full'):
        atomic_write(target, half_then_crash)
    assert target.read_text() == 'old'
    assert sorted(p.name for p in target.parent.iterdir()) == ['manifest.json']


def test_write_and_copy_replace_the_whole_file(tmp_path):
    source = atomic_write(tmp_path / 'step_000010.pt', lambda f: f.write(b'\x00' * 100000))
    atomic_write_text(tmp_path / 'last.pt', 'an older checkpoint')
    atomic_copy(source, tmp_path / 'last.pt')
    assert (tmp_path / 'last.pt').read_bytes() == source.read_bytes()
    assert len(list(tmp_path.iterdir())) == 2
