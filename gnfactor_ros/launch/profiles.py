"""Launch profiles: which nodes a run starts, with which parameter overrides, and when it ends.

A profile is config/launch/<name>.yaml (the same file launch/gnfactor.launch.py reads on a real
ROS 2 install):

    description: one line shown by `gnfactor launch --help`
    until: suite_monitor        # the run ends when this node exits ('' = run until Ctrl-C)
    nodes:                      # started in this order
      bag_play: {bag: bags, restamp: true}
      camera_ingest: {max_age_s: 0.0}
      ...

Each node also reads its own config/<node>.yaml; the profile only overrides. `--set
node.param=value` on the command line overrides the profile (values parsed as YAML).

load_profile checks every node's merged parameters (config/<node>.yaml + profile + --set)
against the node's config dataclass, as the node itself will: an unknown name, a wrong type,
a float that is not finite or a value out of range is refused before any node starts; so is
a model_config that differs between the voxelizer, the policy and the executor.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from gnfactor_ros.launch.process import NODES
from gnfactor_ros.paths import config_dir
from gnfactor_ros.core.params import load_node_config

PROFILES = ('replay', 'sim', 'real')
# The nodes that read the scene (N, bounds, keyframe box) from their model_config: one scene.
SCENE_NODES = ('voxelizer', 'policy', 'linear_motion_executor')
# The nodes that read the arm's geometry (gripper boxes, TCP offset, table) from their
# motion_config: the policy's clearance check must be the executor's.
MOTION_NODES = ('policy', 'linear_motion_executor')


@dataclass(frozen=True)
class Profile:
    name: str
    description: str
    until: str
    nodes: dict[str, dict[str, Any]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        unknown = sorted(set(self.nodes) - set(NODES))
        if unknown:
            raise ValueError(f'profile {self.name!r}: unknown nodes {unknown}, expected some '
                             f'of {list(NODES)}')
        if self.until and self.until not in self.nodes:
            raise ValueError(f'profile {self.name!r}: until={self.until!r} is not one of its '
                             f'nodes {list(self.nodes)}')


def profile_path(name: str) -> Path:
    path = Path(name)
    if path.suffix in ('.yaml', '.yml') and path.is_file():
        return path
    if name not in PROFILES:
        raise ValueError(f'launch profile {name!r}: expected one of {PROFILES} or a .yaml file')
    return config_dir() / 'launch' / f'{name}.yaml'


def load_profile(name: str, overrides: list[str] | tuple[str, ...] = ()) -> Profile:
    """The profile `name` (or a path to one) with `node.param=value` overrides applied."""
    path = profile_path(name)
    data = yaml.safe_load(path.read_text()) or {}
    nodes = {node: dict(params or {}) for node, params in (data.get('nodes') or {}).items()}
    for item in overrides:
        key, sep, value = item.partition('=')
        node, dot, param = key.partition('.')
        if not sep or not dot or not param:
            raise ValueError(f'--set {item!r}: expected node.param=value')
        if node not in nodes:
            raise ValueError(f'--set {item!r}: node {node!r} is not in profile '
                             f'{path.stem!r} (its nodes: {list(nodes)})')
        try:
            nodes[node][param] = yaml.safe_load(value)
        except yaml.YAMLError as error:
            problem = str(getattr(error, 'problem', '') or 'not valid YAML')
            raise ValueError(f'--set {item!r}: value {value!r} is not valid YAML '
                             f'({problem})') from None
    profile = Profile(name=path.stem, description=str(data.get('description', '')),
                      until=str(data.get('until') or ''), nodes=nodes)
    validate_profile(profile)
    return profile


def validate_profile(profile: Profile) -> None:
    """Each node's config built from its YAML defaults plus the profile's parameters, as the
    node will build it; the first bad one raises ValueError naming the node and parameter."""
    from gnfactor_ros.suite.node_docs import config_class      # imports the nodes' logic
    scene_of: dict[str, str] = {}
    motion_of: dict[str, str] = {}
    for node, params in profile.nodes.items():
        try:
            config = load_node_config(config_class(node), node, params)
        except (ValueError, TypeError, FileNotFoundError) as error:
            raise ValueError(f'profile {profile.name!r}, node {node}: {error}') from None
        if node in SCENE_NODES:
            scene_of[node] = config.model_config
        if node in MOTION_NODES:
            motion_of[node] = config.motion_config
    if len(set(scene_of.values())) > 1:
        raise ValueError(f'profile {profile.name!r}: model_config differs between '
                         f'{", ".join(f"{n}={v!r}" for n, v in scene_of.items())}: expected '
                         'one (the voxel scene and the keyframe box come from it)')
    if len(set(motion_of.values())) > 1:
        raise ValueError(f'profile {profile.name!r}: motion_config differs between '
                         f'{", ".join(f"{n}={v!r}" for n, v in motion_of.items())}: expected '
                         "one (the policy checks the executor's gripper against the table)")
