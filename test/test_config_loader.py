"""The one config loader: values coerced by annotation; bad values, unknown and missing keys named.

The first half tests core/config_loader.py on small dataclasses; the second shows that every
config of the package (model, motion, sim, teachers, node parameters, the train CLI) goes
through it.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from typing import Literal

import pytest
import yaml

from gnfactor_ros.core.config_loader import build_dataclass, field_default
from gnfactor_ros.core.scene import ConfigError


@dataclass(frozen=True)
class Inner:
    lr: float = 1e-3
    steps: int = 10
    on: bool = True
    betas: tuple[float, float] = (0.9, 0.999)
    names: tuple[str, ...] = ()
    clip: float | None = None
    mode: Literal['a', 'b'] = 'a'

    def __post_init__(self) -> None:
        if self.lr <= 0:
            raise ConfigError(f'inner.lr={self.lr}: expected > 0')


@dataclass(frozen=True)
class Outer:
    name: str = 'x'
    inner: Inner = field(default_factory=Inner)
    grid: tuple[int, int, int] = (1, 2, 3)


@dataclass(frozen=True)
class Box:
    name: str
    size: float


@dataclass(frozen=True)
class Boxes:
    boxes: tuple[Box, ...] = ()


def test_yaml_exponent_strings_and_ints_become_floats():
    values = yaml.safe_load('inner: {lr: 5e-4}')
    assert values['inner']['lr'] == '5e-4'          # YAML 1.1: no dot, so not a float
    lr = build_dataclass(Outer, values).inner.lr
    assert lr == 5e-4 and type(lr) is float
    lr = build_dataclass(Outer, {'inner': {'lr': 1}}).inner.lr
    assert lr == 1.0 and type(lr) is float


@pytest.mark.parametrize('values, match', [
    ({'steps': 40.0}, r'^inner.steps=40.0: expected int, got float$'),
    ({'steps': True}, r'^inner.steps=True: expected int, got bool$'),
    ({'steps': '40'}, r"^inner.steps='40': expected int, got str$"),
    ({'on': 1}, r'^inner.on=1: expected bool, got int$'),
    ({'on': 'yes'}, r"^inner.on='yes': expected bool, got str$"),
    ({'lr': 'fast'}, r"^inner.lr='fast': expected float, got str$"),
    ({'lr': True}, r'^inner.lr=True: expected float, got bool$'),
    ({'clip': 'x'}, r"^inner.clip='x': expected float or null, got str$"),
    ({'mode': 'c'}, r"^inner.mode='c': expected one of \['a', 'b'\], got str$"),
    ({'names': 'abc'}, r"^inner.names='abc': expected a list of str, got str$"),
    ({'names': ['a', 3]}, r'^inner.names\[1\]=3: expected str, got int$'),
    ({'betas': [0.9]}, r'^inner.betas=\[0.9\]: expected a list of 2 float, got list$'),
])
def test_a_bad_value_is_named_with_its_path_value_and_expectation(values, match):
    with pytest.raises(ConfigError, match=match):
        build_dataclass(Outer, {'inner': values})


def test_a_name_must_be_a_string():
    with pytest.raises(ConfigError, match=r'^name=3: expected str, got int$'):
        build_dataclass(Outer, {'name': 3})


@pytest.mark.parametrize('text', ['lr: .inf', 'lr: -.inf', 'lr: .nan', "lr: 'nan'"])
def test_non_finite_floats_are_refused(text):
    with pytest.raises(ConfigError, match=r'^inner.lr=.*: expected a finite number$'):
        build_dataclass(Outer, {'inner': yaml.safe_load(text)})


def test_unknown_keys_are_named_with_the_section_path_and_the_known_keys():
    with pytest.raises(ConfigError, match=r"^inner: unknown key\(s\) \['lrr'\] \(known: betas, "
                                          r'clip, lr, mode, names, on, steps\)$'):
        build_dataclass(Outer, {'inner': {'lrr': 1e-3}})
    with pytest.raises(ConfigError, match=r"^unknown key\(s\) \['nme'\] \(known: grid, inner, "
                                          r'name\)$'):
        build_dataclass(Outer, {'nme': 'y'})
    with pytest.raises(ConfigError, match=r"^cfg.yaml: inner: unknown key\(s\) \['lrr'\]"):
        build_dataclass(Outer, {'inner': {'lrr': 1e-3}}, source='cfg.yaml')


def test_missing_keys_are_refused_with_require_all_and_without_a_default():
    assert build_dataclass(Inner, {'lr': 0.5}) == Inner(lr=0.5)         # defaults fill in
    with pytest.raises(ConfigError, match=r"^Inner: unknown parameters \['x'\], missing "
                                          r"\['betas', 'clip', 'mode', 'names', 'on', 'steps'\] "
                                          r'\(known: betas, '):
        build_dataclass(Inner, {'lr': 0.5, 'x': 1}, 'Inner', require_all=True, noun='parameters')
    with pytest.raises(ConfigError, match=r"^boxes\[0\]: missing \['size'\]"):
        build_dataclass(Boxes, {'boxes': [{'name': 'a'}]})


def test_nested_sections_tuples_and_optionals():
    config = build_dataclass(Outer, {'name': 'y', 'grid': [4, 5, 6], 'inner': {
        'betas': [0.5, 1], 'names': ['a', 'b'], 'clip': 2, 'mode': 'b'}})
    assert config == Outer('y', Inner(betas=(0.5, 1.0), names=('a', 'b'), clip=2.0, mode='b'),
                           (4, 5, 6))
    assert type(config.inner.betas) is tuple and type(config.inner.clip) is float
    assert build_dataclass(Outer, {'inner': {'clip': None}}).inner.clip is None
    assert build_dataclass(Outer, {'inner': Inner(lr=2.0)}).inner.lr == 2.0   # built already
    boxes = build_dataclass(Boxes, {'boxes': [{'name': 'a', 'size': 1}]}).boxes
    assert boxes == (Box('a', 1.0),)
    with pytest.raises(ConfigError, match=r'^grid\[1\]=2.5: expected int, got float$'):
        build_dataclass(Outer, {'grid': [1, 2.5, 3]})
    with pytest.raises(ConfigError, match=r'^inner=3: expected Inner \(a mapping\), got int$'):
        build_dataclass(Outer, {'inner': 3})


def test_the_dataclass_checks_still_run_after_coercion():
    with pytest.raises(ConfigError, match=r'^inner.lr=-0.001: expected > 0$'):
        build_dataclass(Outer, {'inner': {'lr': '-1e-3'}})


def test_field_default_reads_the_dataclass():
    assert field_default(Outer, 'name') == 'x' and field_default(Outer, 'inner') == Inner()
    with pytest.raises(TypeError, match='Box.size has no default'):
        field_default(Box, 'size')


# -- the adopters --------------------------------------------------------------------------------

def test_model_config_coerces_yaml_strings_and_refuses_a_float_voxel_size(tmp_path):
    from gnfactor_ros.model.config import config_from_dict, load_config
    assert config_from_dict({'optim': {'lr': '5e-4'}}).optim.lr == 5e-4
    path = tmp_path / 'model_x.yaml'
    path.write_text('optim: {lr: 1e-3, warmup_steps: 10}\n')
    assert load_config(path).optim.lr == 1e-3
    with pytest.raises(ConfigError, match=r'^scene.voxel_size=40.0: expected int, got float$'):
        config_from_dict({'scene': {'voxel_size': 40.0}})
    path.write_text('scene: {voxel_size: 40.0}\n')
    with pytest.raises(ConfigError, match=re.escape(f'{path}: scene.voxel_size=40.0: expected')):
        load_config(path)


def test_a_checkpoint_config_loads_back_as_stored_or_through_json():
    from gnfactor_ros.model.config import config_from_dict, load_config
    for name in ('cpu', 'paper'):
        config = load_config(name)
        assert config_from_dict(config.to_dict()) == config
        assert config_from_dict(json.loads(json.dumps(config.to_dict()))) == config  # lists


def test_motion_config_refuses_unknown_keys_and_coerces_values():
    from gnfactor_ros.motion.config import motion_config_from_dict
    with pytest.raises(ConfigError, match=r"^ik: unknown key\(s\) \['dampin'\] \(known: "):
        motion_config_from_dict({'ik': {'dampin': 0.1}})
    assert motion_config_from_dict({'ik': {'damping': '1e-3'}}).ik.damping == 1e-3
    with pytest.raises(ConfigError, match=r'^ik.max_iterations=60.0: expected int'):
        motion_config_from_dict({'ik': {'max_iterations': 60.0}})


def test_sim_config_goes_through_the_loader(tmp_path):
    from gnfactor_ros.sim.config import load_sim_config
    path = tmp_path / 'sim.yaml'
    path.write_text('physics: {timestep_s: 1e-3}\n')
    assert load_sim_config(path).physics.timestep_s == 1e-3
    path.write_text('recording: {arrival_rest_frames: 1.0}\n')
    with pytest.raises(ConfigError, match=re.escape(
            f'{path}: recording.arrival_rest_frames=1.0: expected int, got float')):
        load_sim_config(path)


def test_teacher_config_goes_through_the_loader():
    from gnfactor_ros.foundation.config import teacher_config_from_dict
    with pytest.raises(ConfigError, match=r'^teacher.pool=2.0: expected int, got float$'):
        teacher_config_from_dict({'pool': 2.0})
    with pytest.raises(ConfigError, match=r"^teacher.language.max_tokens='77': expected int"):
        teacher_config_from_dict({'language': {'max_tokens': '77'}})


def test_a_node_parameter_of_the_wrong_type_is_refused():
    from gnfactor_ros.suite.executor import ExecutorConfig
    from gnfactor_ros.core.params import load_node_config
    with pytest.raises(ValueError, match=r'^ExecutorConfig.request_steps=1: expected bool, '
                                         'got int$'):
        load_node_config(ExecutorConfig, 'linear_motion_executor', {'request_steps': 1})
    with pytest.raises(ValueError, match=r'^ExecutorConfig.max_steps=25.0: expected int'):
        load_node_config(ExecutorConfig, 'linear_motion_executor', {'max_steps': 25.0})


def test_the_train_cli_takes_its_defaults_from_the_dataclasses():
    from gnfactor_ros.cli.main import build_parser
    from gnfactor_ros.training.cache import DatasetConfig
    from gnfactor_ros.training.trainer import TrainConfig
    args = build_parser().parse_args(['train', '--bags', 'b', '--out', 'o'])
    for name in ('seed', 'checkpoint_every', 'log_every', 'render_every'):
        assert getattr(args, name) == field_default(TrainConfig, name), name
    assert args.config == field_default(DatasetConfig, 'model_config')
    assert (args.teacher, args.teacher_model) == (field_default(DatasetConfig, 'teacher'),
                                                  field_default(DatasetConfig, 'teacher_model'))
