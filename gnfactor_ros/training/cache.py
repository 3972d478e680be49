"""The on-disk dataset cache: demo bags -> one RawSample per keyframe step, built once.

Layout of a cache directory:
  manifest.json        format version, the bags (name, size, content hash), the settings, the
                       sample list (per sample its scalars and view names/stamps) and
                       manifest_hash, the hash a checkpoint stores as its data_manifest_hash
  samples/<id>.npz     per sample, compressed: points (M, 3) float32, colors (M, 3) uint8,
                       view_images (V, H, W, 3) uint8, view_intrinsics (V, 3, 3),
                       view_camera_to_base (V, 4, 4), view_stamps (V,) int64
  features/            the teacher's feature maps per view (gnfactor_ros.foundation.precompute's
                       cache: float16, palette-compressed for sim_semantic), read at load()

A bag's content hash is the sha256 of its metadata.yaml bytes plus the name, size and mtime (ns)
of every .mcap in it (a bare .mcap: its name, size and mtime): cheap, and any re-recording
changes it. manifest_hash = sha256 of (format, bag hashes, settings); a build whose manifest
has the same hash and all sample files present is reused. Extraction is in training/extract.py.

Bad bags (data.bag_check.BadBag: truncated, empty, corrupt metadata.yaml) refuse the whole
build, naming each: a dataset never silently holds fewer demos than the folder has.
"""

from __future__ import annotations

import dataclasses
import fcntl
import hashlib
import json
import logging
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from gnfactor_ros.core.atomic import atomic_write
from gnfactor_ros.core.scene import ConfigError, require
from gnfactor_ros.data.bag_check import find_bags, split_bad
from gnfactor_ros.model.config import load_config
from gnfactor_ros.foundation import TeacherConfig, build_teacher, open_feature_cache
from gnfactor_ros.foundation.registry import teacher_backends
from gnfactor_ros.training.sample import RawSample, TargetViews

LOG = logging.getLogger(__name__)
FORMAT_VERSION = 1
BAG_HASH_METHOD = 'sha256(metadata.yaml bytes + per .mcap: name, size, mtime_ns)'
# Settings that change how the cache is computed but not what it holds. model_config is only
# validated: the extraction reads the bags, the camera and the teacher, never the model, so
# two runs of different heads or fields (or 'cpu' vs 'config/model_cpu.yaml') share a cache.
_NOT_IDENTITY = ('teacher_device', 'model_config')


@dataclass(frozen=True)
class DatasetConfig:
    """What a dataset cache is built with (every field but teacher_device is in its hash)."""

    model_config: str = 'cpu'         # model config name or YAML path (validated: it must load)
    teacher: str = 'sim_semantic'     # teacher backend (gnfactor_ros.foundation)
    teacher_model: str = ''           # the teacher's model folder / hub id ('' = its default)
    views_per_sample: int = 0         # target views kept per sample (0 = all recorded)
    feature_pool: int = 1             # average-pool the teacher maps by this factor
    camera: str = 'front'             # the policy camera
    # PerAct's demo augmentation: > 0 also makes a sample of every demo_stride-th front frame
    # between a step's first frame and its keyframe, with that keyframe as the target (no target
    # views: those exist at rest frames only). 0: one sample per keyframe step.
    # Measured (PerAct, stride 5, 3000 steps, 450 episodes): 0% closed loop against 14.7%
    # without. The policy repeats the keyframe it has just reached: the last frames before an
    # arrival (target: that keyframe) look like the next step's first frame. Off until fixed.
    demo_stride: int = 0
    # Instruction-contrastive first steps (training/extract.py): the first frame once more per
    # other instruction it can follow, with that instruction's first keyframe (bags recorded
    # by `gnfactor sim record` list them). With the whitened FiLM (heads.film_input) the
    # shipped pair trained on them: 450 episodes, PerAct 42.4%, GNFactor 43.6% (35.3 / 28.2%
    # before; with the pooled FiLM they had not helped: 27.6 / 28.2%, bench/RESULTS.md). Off
    # here because a real cell's bags list none; `gnfactor bench learning` turns it on.
    instruction_alternatives: bool = False
    teacher_device: str = 'cpu'

    def __post_init__(self) -> None:
        require(isinstance(self.model_config, str) and bool(self.model_config),
                f'dataset.model_config={self.model_config!r}: expected a config name or path')
        require(self.teacher in teacher_backends(),
                f'dataset.teacher={self.teacher!r}: expected one of {list(teacher_backends())}')
        require(isinstance(self.views_per_sample, int) and not isinstance(
            self.views_per_sample, bool) and self.views_per_sample >= 0,
            f'dataset.views_per_sample={self.views_per_sample!r}: expected an int >= 0')
        require(isinstance(self.demo_stride, int) and not isinstance(self.demo_stride, bool)
                and self.demo_stride >= 0,
                f'dataset.demo_stride={self.demo_stride!r}: expected an int >= 0 (0 = off)')
        require(isinstance(self.instruction_alternatives, bool),
                f'dataset.instruction_alternatives={self.instruction_alternatives!r}: expected '
                'true or false')
        require(isinstance(self.feature_pool, int) and self.feature_pool >= 1,
                f'dataset.feature_pool={self.feature_pool!r}: expected an int >= 1')
        require(isinstance(self.camera, str) and bool(self.camera.strip()),
                f'dataset.camera={self.camera!r}: expected a camera name')
        load_config(self.model_config)   # raises ConfigError naming the bad value

    def teacher_config(self) -> TeacherConfig:
        """The teacher these features come from."""
        return TeacherConfig(backend=self.teacher, model=self.teacher_model,
                             pool=self.feature_pool, device=self.teacher_device)

    def identity(self) -> dict:
        """The settings that go into the manifest hash."""
        values = dataclasses.asdict(self)
        if not values['demo_stride']:
            del values['demo_stride']       # off: caches built before it existed stay valid
        if not values['instruction_alternatives']:
            del values['instruction_alternatives']
        return {k: v for k, v in values.items() if k not in _NOT_IDENTITY}


def list_bags(bags: list[Path] | Path) -> list[Path]:
    """A folder of bags (sorted), one bag folder or .mcap, or a list of them."""
    if isinstance(bags, (str, Path)):
        root = Path(bags)
        if (root / 'metadata.yaml').is_file() or root.suffix == '.mcap':
            return [root]
        if not root.is_dir():
            raise FileNotFoundError(f'bags {root}: not a bag or a folder of bags')
        found = find_bags(root)
        if not found:
            raise FileNotFoundError(f'bags {root}: no bag folders (metadata.yaml) or .mcap')
        return found
    paths = [Path(p) for p in bags]
    if not paths:
        raise ValueError('bags: expected at least one bag')
    return paths


def refuse_bad_bags(paths: list[Path]) -> None:
    """ValueError naming every bad bag (one line), before any work: training on the others
    would silently be training on less than asked for."""
    _, bad = split_bad(paths)
    if bad:
        raise ValueError(f'dataset: {len(bad)} of {len(paths)} bags cannot be read (fix or '
                         f'remove them; the dataset never leaves one out): '
                         + '; '.join(str(e) for e in bad))


def bag_fingerprint(path: Path) -> dict:
    """name, path, total size and content hash of a bag (module docstring: BAG_HASH_METHOD)."""
    path = Path(path)
    digest = hashlib.sha256()
    if path.is_dir():
        meta = path / 'metadata.yaml'
        digest.update(meta.read_bytes())
        files = sorted(path.glob('*.mcap'))
    else:
        files = [path]
    size = 0
    for f in files:
        stat = f.stat()
        size += stat.st_size
        digest.update(f'\0{f.name}\0{stat.st_size}\0{stat.st_mtime_ns}'.encode())
    if path.is_dir():
        size += (path / 'metadata.yaml').stat().st_size
    return {'name': path.name if path.is_dir() else path.stem, 'path': str(path.resolve()),
            'size': size, 'hash': digest.hexdigest()}


def manifest_hash_of(bags: list[dict], config: DatasetConfig) -> str:
    """sha256 over the format version, the bags' names and hashes and the settings."""
    identity = {'format': FORMAT_VERSION, 'settings': config.identity(),
                'bags': [{'name': b['name'], 'hash': b['hash']} for b in bags]}
    return hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()


class DatasetCache:
    """A built cache directory: sample ids, manifest hash, instructions, load(i) -> RawSample."""

    def __init__(self, directory: Path, *, built: bool = False) -> None:
        self.directory = Path(directory)
        self.manifest = json.loads((self.directory / 'manifest.json').read_text())
        if self.manifest.get('format') != FORMAT_VERSION:
            raise ValueError(f'dataset cache {self.directory}: format '
                             f'{self.manifest.get("format")!r}, expected {FORMAT_VERSION}')
        self.built = built              # True when this call (re)built it, False when reused
        self.config = DatasetConfig(**self.manifest['settings'])
        self._entries: list[dict] = self.manifest['samples']
        self._features = None

    @property
    def manifest_hash(self) -> str:
        return self.manifest['manifest_hash']

    @property
    def samples(self) -> list[str]:
        return [e['id'] for e in self._entries]

    @property
    def instructions(self) -> list[str]:
        return sorted({e['instruction'] for e in self._entries})

    def __len__(self) -> int:
        return len(self._entries)

    def entry(self, i: int) -> dict:
        """The manifest record of sample i (scalars, stamp_ns, view names and stamps)."""
        return self._entries[i]

    def load(self, i: int, views: list[int] | None = None) -> RawSample:
        """Sample i with its target views (all, or those indices) and their features (float16).

        Dense teacher maps are large (128 x 128 x 384 float16 = 12 MiB a view), so a sampler
        that uses one view asks for that one only.
        """
        e = self._entries[i]
        with np.load(self.directory / 'samples' / f'{e["id"]}.npz', allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        chosen = list(range(len(e['views']))) if views is None else [int(v) for v in views]
        if any(not 0 <= v < len(e['views']) for v in chosen):
            raise IndexError(f'sample {e["id"]}: views {chosen}, it has {len(e["views"])}')
        target = None
        if chosen:
            target = TargetViews(images=arrays['view_images'][chosen],
                                 intrinsics=arrays['view_intrinsics'][chosen],
                                 camera_to_base=arrays['view_camera_to_base'][chosen],
                                 features=self._load_features([e['feature_ids'][v]
                                                               for v in chosen],
                                                              e['feature_instruction']),
                                 names=tuple(e['views'][v] for v in chosen))
        return RawSample(
            points=arrays['points'], colors=arrays['colors'],
            gripper_open=e['gripper_open'], finger_positions=tuple(e['finger_positions']),
            step=e['step'], episode_keyframes=e['episode_keyframes'],
            instruction=e['instruction'],
            keyframe_position=np.asarray(e['keyframe_position'], np.float64),
            keyframe_quaternion=np.asarray(e['keyframe_quaternion'], np.float64),
            keyframe_gripper_open=e['keyframe_gripper_open'],
            keyframe_ignore_collision=e['keyframe_ignore_collision'],
            views=target, bag=e['bag'], frame=e['frame'])

    def _load_features(self, view_ids: list[str], instruction: str) -> np.ndarray:
        if self._features is None:
            self._features = open_feature_cache(self.config.teacher_config(),
                                                self.directory / 'features')
        maps = []
        for view_id in view_ids:
            fmap = self._features.load(view_id, instruction)
            if fmap is None:
                raise FileNotFoundError(f'dataset cache {self.directory}: teacher features of '
                                        f'{view_id!r} missing; delete manifest.json to rebuild')
            maps.append(fmap.features.numpy().astype(np.float16))       # (h, w, F)
        return np.stack(maps)                                           # (V, h, w, F)


def _legacy_hash(manifest: dict, fingerprints: list[dict], config: DatasetConfig) -> str:
    """The hash a cache built before model_config left the identity has for these bags and
    settings: the same identity with the manifest's own model_config in it."""
    old = (manifest.get('settings') or {}).get('model_config')
    if not isinstance(old, str):
        return ''
    identity = {'format': FORMAT_VERSION, 'settings': {**config.identity(), 'model_config': old},
                'bags': [{'name': b['name'], 'hash': b['hash']} for b in fingerprints]}
    return hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()


def _reusable(directory: Path, manifest_hash: str, fingerprints: list[dict],
              config: DatasetConfig) -> bool:
    path = directory / 'manifest.json'
    if not path.is_file():
        return False
    try:
        manifest = json.loads(path.read_text())
    except ValueError:
        return False
    same = manifest.get('manifest_hash') in (manifest_hash,
                                             _legacy_hash(manifest, fingerprints, config))
    return same and all(
        (directory / 'samples' / f'{e["id"]}.npz').is_file() for e in manifest['samples'])


def _rebuild_reason(directory: Path, fingerprints: list[dict], config: DatasetConfig) -> str:
    """What differs from the cache already in directory ('' when there is none): settings by
    name and value, and the counts of bags added, removed and changed."""
    try:
        old = json.loads((directory / 'manifest.json').read_text())
    except (OSError, ValueError):
        return ''
    reasons = []
    # Settings an older cache did not record had their default then (e.g. demo_stride 0).
    before, now = old.get('settings') or {}, dataclasses.asdict(config)
    defaults = dataclasses.asdict(DatasetConfig())
    for key in sorted(now):
        if key not in _NOT_IDENTITY and before.get(key, defaults[key]) != now[key]:
            reasons.append(f'{key} {before.get(key, defaults[key])!r} -> {now[key]!r}')
    old_bags = {b['name']: b['hash'] for b in old.get('bags') or []}
    new_bags = {b['name']: b['hash'] for b in fingerprints}
    added, removed = set(new_bags) - set(old_bags), set(old_bags) - set(new_bags)
    changed = [n for n in set(new_bags) & set(old_bags) if new_bags[n] != old_bags[n]]
    for count, what in ((len(added), 'added'), (len(removed), 'removed'),
                        (len(changed), 'changed')):
        if count:
            reasons.append(f'{count} bags {what}')
    return '; '.join(reasons) or 'its samples are incomplete or its format is older'


def build_dataset(bags: list[Path] | Path, cache_dir: Path, config: DatasetConfig, *,
                  progress: bool = True) -> DatasetCache:
    """Build the cache from demo bags, or reuse it when the bags and settings are unchanged."""
    if not isinstance(config, DatasetConfig):
        raise ConfigError(f'config {config!r}: expected a DatasetConfig')
    paths = list_bags(bags)
    refuse_bad_bags(paths)
    fingerprints = [bag_fingerprint(p) for p in paths]
    names = [f['name'] for f in fingerprints]
    if len(set(names)) != len(names):
        raise ValueError(f'bags {names}: names must be unique (they name the samples)')
    digest = manifest_hash_of(fingerprints, config)
    directory = Path(cache_dir)
    directory.mkdir(parents=True, exist_ok=True)
    # Two trainings on one cache (`bench learning --only gnfactor & --only peract`): the second
    # waits here for the first's build and then reuses it, instead of deleting its samples.
    with open(directory / '.build.lock', 'w') as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        return _build_locked(paths, fingerprints, digest, directory, config, progress)


def _build_locked(paths: list[Path], fingerprints: list[dict], digest: str, directory: Path,
                  config: DatasetConfig, progress: bool) -> DatasetCache:
    from gnfactor_ros.training.extract import extract_bag   # bag reading only when building
    if _reusable(directory, digest, fingerprints, config):
        cache = DatasetCache(directory)
        LOG.info('dataset cache %s: reusing (%s, same bags and settings)', directory,
                 cache.manifest_hash[:12])
        return cache
    stale = _rebuild_reason(directory, fingerprints, config)
    if stale:
        # The old samples are deleted below: say why, so a cache shared by runs with other
        # settings (e.g. model_config 'cpu' vs 'config/model_cpu.yaml') is not lost silently.
        LOG.warning('dataset cache %s: rebuilding, its samples are replaced (%s)', directory,
                    stale)
    LOG.info('dataset cache %s: building from %d bags', directory, len(paths))
    (directory / 'manifest.json').unlink(missing_ok=True)   # invalid until the build completes
    shutil.rmtree(directory / 'samples', ignore_errors=True)
    (directory / 'samples').mkdir(parents=True)
    teacher = build_teacher(config.teacher_config())
    entries: list[dict] = []
    bar = tqdm(list(zip(paths, fingerprints)), disable=not progress, unit='bag', desc='dataset')
    for path, fingerprint in bar:
        for entry, arrays in extract_bag(path, fingerprint['name'], config, teacher,
                                         directory / 'features'):
            out = directory / 'samples' / f'{entry["id"]}.npz'
            atomic_write(out, lambda f: np.savez_compressed(f, **arrays))
            entries.append(entry)
        bar.set_postfix(samples=len(entries))
    manifest = {'format': FORMAT_VERSION, 'bag_hash_method': BAG_HASH_METHOD,
                'bags': fingerprints, 'settings': dataclasses.asdict(config),
                'samples': entries, 'manifest_hash': digest}
    atomic_write(directory / 'manifest.json',
                 lambda f: f.write(json.dumps(manifest, indent=1).encode()))
    LOG.info('dataset cache %s: %d samples from %d bags (%s)', directory, len(entries),
             len(paths), digest[:12])
    return DatasetCache(directory, built=True)
