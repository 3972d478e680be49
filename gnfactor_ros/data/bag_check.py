"""Bad bags: one exception, BadBag, raised by every bag read, with one line naming the bag and
the problem (truncated, empty, not an mcap, corrupt chunk, metadata.yaml not UTF-8 / not YAML /
not rosbag2's schema).

rosbags' own errors are a multi-line YAML dump, a UnicodeDecodeError, a KeyError or a zstd error
from deep inside a read; the cheap checks here (metadata.yaml parsed and checked against the
keys rosbags needs, the mcap magic at both ends, the message count) run before rosbags opens a
bag, and open_bag / raw_messages translate whatever rosbags still raises. check_bag reads no
messages: a chunk corrupted in the middle of a file only shows while reading it (raw_messages).
"""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path
from typing import Collection, Iterator

import yaml
from rosbags.rosbag2 import Reader

MCAP_MAGIC = b'\x89MCAP0\r\n'        # the first and the last 8 bytes of every mcap file
META = 'metadata.yaml'
INFO = 'rosbag2_bagfile_information'
# What rosbags reads from metadata.yaml (DirectoryReader.open): key -> type, nested.
_SCHEMA = {
    'version': int, 'storage_identifier': str, 'relative_file_paths': [str],
    'duration': {'nanoseconds': int}, 'starting_time': {'nanoseconds_since_epoch': int},
    'message_count': int,
    'topics_with_message_count': [{'message_count': int, 'topic_metadata': {
        'name': str, 'type': str, 'serialization_format': str}}],
}


class BadBag(ValueError):
    """A bag that cannot be read: str() is 'bag <path>: <problem>', one line."""

    def __init__(self, path: Path | str, problem: str) -> None:
        self.path = Path(path)
        self.problem = ' '.join(str(problem).split())       # YAML errors span lines
        super().__init__(f'bag {self.path}: {self.problem}')


def _check_schema(value: object, spec: object, where: str) -> str:
    """'' when value matches spec, else the first mismatch, named by its dotted key."""
    if isinstance(spec, dict):
        if not isinstance(value, dict):
            return f'{where} is {type(value).__name__}, expected a mapping'
        for key, sub in spec.items():
            if key not in value:
                return f'missing key {where}.{key}'
            problem = _check_schema(value[key], sub, f'{where}.{key}')
            if problem:
                return problem
        return ''
    if isinstance(spec, list):
        if not isinstance(value, list):
            return f'{where} is {type(value).__name__}, expected a list'
        return next((p for i, item in enumerate(value)
                     if (p := _check_schema(item, spec[0], f'{where}[{i}]'))), '')
    if not isinstance(value, spec) or isinstance(value, bool):
        return f'{where} is {value!r:.40}, expected {spec.__name__}'
    return ''


def load_metadata(folder: Path) -> dict:
    """The rosbag2_bagfile_information mapping of a bag folder's metadata.yaml, checked."""
    folder = Path(folder)
    try:
        data = (folder / META).read_bytes()
    except FileNotFoundError:
        raise BadBag(folder, f'no {META} (a recording cut off? `gnfactor bag reindex '
                             f'{folder}` rebuilds it)') from None
    except OSError as error:
        raise BadBag(folder, f'{META} cannot be read ({error.strerror})') from None
    try:
        text = data.decode('utf-8')
    except UnicodeDecodeError as error:
        raise BadBag(folder, f'{META} is not UTF-8 (byte 0x{data[error.start]:02x} at offset '
                             f'{error.start})') from None
    try:
        meta = yaml.load(text, Loader=getattr(yaml, 'CSafeLoader', yaml.SafeLoader))
    except yaml.YAMLError as error:
        mark = getattr(error, 'problem_mark', None)
        where = f'line {mark.line + 1}: ' if mark is not None else ''
        problem = getattr(error, 'problem', None) or 'unparsable'
        raise BadBag(folder, f'{META} is not valid YAML ({where}{problem})') from None
    if meta is None:
        raise BadBag(folder, f'{META} is empty')
    if not isinstance(meta, dict) or INFO not in meta:
        raise BadBag(folder, f'{META} is not rosbag2 metadata (missing key {INFO})')
    problem = _check_schema(meta[INFO], _SCHEMA, INFO)
    custom = meta[INFO].get('custom_data')
    if not problem and custom is not None and not isinstance(custom, dict):
        problem = f'{INFO}.custom_data is {type(custom).__name__}, expected a mapping'
    if problem:
        raise BadBag(folder, f'{META}: {problem}')
    return meta[INFO]


def _check_mcap(file: Path, bag: Path) -> None:
    """The mcap magic at both ends: a file cut off while writing has no footer."""
    name = file.name if file != bag else 'the file'
    try:
        size = file.stat().st_size
        with file.open('rb') as f:
            head = f.read(8)
            f.seek(max(0, size - 8))
            tail = f.read(8)
    except OSError as error:
        raise BadBag(bag, f'{name} cannot be read ({error.strerror})') from None
    if size == 0:
        raise BadBag(bag, f'empty: {name} has 0 bytes')
    if head != MCAP_MAGIC and not (len(head) < 8 and MCAP_MAGIC.startswith(head)):
        raise BadBag(bag, f'not an mcap file: {name} does not start with the mcap magic')
    if size < 16 or tail != MCAP_MAGIC:
        hint = f'`gnfactor bag reindex {bag}` may recover it' if file != bag else 'cut off?'
        raise BadBag(bag, f'truncated: {name} ({size} bytes) ends without the mcap footer '
                          f'({hint})')


def _storage_files(path: Path) -> tuple[dict | None, list[Path]]:
    """(metadata or None for a bare .mcap, the storage files), checked to exist."""
    if path.is_dir():
        meta = load_metadata(path)
        files = [path / Path(p).name for p in meta['relative_file_paths']]
        missing = [f.name for f in files if not f.is_file()]
        if missing:
            raise BadBag(path, f'{META} lists {missing}, not in the folder')
        if not files:
            raise BadBag(path, f'empty: {META} lists no storage files')
        return meta, files
    if not path.exists():
        raise FileNotFoundError(f'bag {path}: not found')
    return None, [path]


def _precheck(path: Path) -> bool:
    """The checks before rosbags: files, magic, message count; True when the count is known."""
    meta, files = _storage_files(path)
    for file in files:
        if file.suffix == '.mcap':
            _check_mcap(file, path)
    if meta is not None and meta['message_count'] == 0:
        raise BadBag(path, 'empty: no messages')
    return meta is not None


@contextmanager
def open_bag(path: Path) -> Iterator[Reader]:
    """An open rosbags Reader of a checked bag; BadBag for every way it can be bad."""
    path = Path(path)
    _precheck(path)
    reader = Reader(path)
    try:
        reader.open()
    except Exception as error:       # noqa: BLE001 - rosbags' errors, from the file's bytes
        raise BadBag(path, f'cannot be opened ({type(error).__name__}: {error})') from None
    try:
        if reader.message_count == 0:
            raise BadBag(path, 'empty: no messages')
        yield reader
    finally:
        reader.close()


def raw_messages(reader: Reader, path: Path, connections: Collection | None = None,
                 ) -> Iterator[tuple[object, int, bytes]]:
    """reader.messages(connections) (None: all), with a read error raised as BadBag."""
    items = reader.messages() if connections is None else reader.messages(connections)
    while True:
        try:
            item = next(items, None)
        except Exception as error:   # noqa: BLE001 - zstd/rosbags errors reading the bytes
            raise BadBag(path, f'corrupt: {type(error).__name__}: {error}') from None
        if item is None:
            return
        yield item


def check_bag(path: Path) -> None:
    """BadBag unless the bag opens with messages (reads none: cheap for any size)."""
    # A folder's metadata.yaml counts its messages: no need for rosbags' open, which parses
    # it again (slowly: about 0.1 s for a 50 kB metadata.yaml). A bare .mcap's count is in its
    # summary, which rosbags reads.
    if not _precheck(Path(path)):
        with open_bag(path):
            pass


def find_bags(folder: Path) -> list[Path]:
    """The bags in a folder, sorted: rosbag2 folders, bare .mcap files, and folders holding
    .mcap files without metadata.yaml (bad bags, listed so a check names them instead of a
    listing silently leaving them out)."""
    return sorted(p for p in Path(folder).iterdir()
                  if (p.is_file() and p.suffix == '.mcap')
                  or (p.is_dir() and ((p / META).is_file() or any(p.glob('*.mcap')))))


def split_bad(paths: list[Path]) -> tuple[list[Path], list[BadBag]]:
    """(the bags that pass check_bag, the BadBag of each one that does not)."""
    good, bad = [], []
    for path in paths:
        try:
            check_bag(path)
        except BadBag as error:
            bad.append(error)
        else:
            good.append(path)
    return good, bad


def refuse_if_none_readable(paths: list[Path], bad: list[BadBag]) -> None:
    """BadBag when nothing is left to go on with: the one bag given, or every bag of the
    folder, is bad (a folder with some good ones plays those: the callers decide)."""
    if bad and len(bad) == len(paths):
        raise bad[0] if len(bad) == 1 else BadBag(
            bad[0].path.parent, f'none of its {len(bad)} bags can be read: '
                                + '; '.join(str(e) for e in bad))
