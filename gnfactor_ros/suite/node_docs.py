"""msgs_doc/nodes.md from the code: every node's parameters, defaults and descriptions.

Run `python -m gnfactor_ros.suite.node_docs > msgs_doc/nodes.md` after changing a node's config
dataclass or config/<node>.yaml; test_node_docs fails while the file is out of date.
"""

from __future__ import annotations

import ast
import dataclasses
import importlib
import importlib.util
import sys
from pathlib import Path

from gnfactor_ros.core.params import node_defaults

# node -> (module, config dataclass); the node's own file holds its one-line summary.
NODE_CONFIGS = {
    'camera_ingest': ('gnfactor_ros.suite.camera_ingest', 'CameraIngestConfig'),
    'voxelizer': ('gnfactor_ros.suite.voxelizer_node', 'VoxelizerConfig'),
    'policy': ('gnfactor_ros.suite.policy_runner', 'PolicyConfig'),
    'linear_motion_executor': ('gnfactor_ros.suite.executor', 'ExecutorConfig'),
    'xarm7_sim': ('gnfactor_ros.sim.live', 'XArm7SimConfig'),
    'bag_play': ('gnfactor_ros.suite.bag_play_plan', 'BagPlayConfig'),
    'bag_record': ('gnfactor_ros.suite.bag_record', 'BagRecordConfig'),
    'suite_monitor': ('gnfactor_ros.suite.monitor', 'SuiteMonitorConfig'),
}


def node_summary(node: str) -> str:
    """The first line of gnfactor_ros/nodes/<node>.py's docstring (read, not imported)."""
    path = Path(importlib.util.find_spec(f'gnfactor_ros.nodes.{node}').origin)
    docstring = ast.get_docstring(ast.parse(path.read_text())) or ''
    return docstring.splitlines()[0] if docstring else ''


def config_class(node: str) -> type:
    module, name = NODE_CONFIGS[node]
    return getattr(importlib.import_module(module), name)


def _value(value: object) -> str:
    return f'`{value!r}`' if not isinstance(value, list) else f'`{value}`'


def render() -> str:
    lines = ['# Node parameters', '',
             'Generated from the config dataclasses and config/<node>.yaml by',
             '`python -m gnfactor_ros.suite.node_docs > msgs_doc/nodes.md` (a test keeps it '
             'current).', 'Every node runs as `ros2 run gnfactor_ros <node>` after colcon '
             'build, or as', '`python -P -m gnfactor_ros.nodes.<node>` (-P: a gnfactor_ros/ '
             'folder in the current directory never shadows the installed package), and takes '
             '`--ros-args -p name:=value` or `--params-file config/<node>.yaml`.', '']
    for node in NODE_CONFIGS:
        cls = config_class(node)
        defaults = node_defaults(node)
        lines += [f'## {node}', '', node_summary(node), '',
                  '| parameter | default | description |', '|---|---|---|']
        for field in dataclasses.fields(cls):
            lines.append(f'| `{field.name}` | {_value(defaults[field.name])} | '
                         f'{field.metadata.get("description", "")} |')
        lines.append('')
    return '\n'.join(lines)


if __name__ == '__main__':
    sys.stdout.write(render())
