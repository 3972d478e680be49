"""Layers only look down: every import inside gnfactor_ros (lazy ones included) points to a
package of a lower layer, or to its own package.

The order follows the data flow bag -> ingest -> grid -> policy -> plan -> arm, with the pure
pieces at the bottom and the processes at the top (DESIGN.md, "Layers").
"""

import ast
from pathlib import Path

import gnfactor_ros

PACKAGE = Path(gnfactor_ros.__file__).parent

LAYERS = (
    ('paths', 'runtime', 'robot_description'),    # where files are; process set-up; the URDF
    ('core',),                          # shared types, scene, voxelizer, config loading
    ('model', 'motion', 'foundation'),  # the network; IK and planning; 2D teachers, language
    ('data',),                          # bags and messages of all of the above (plans included)
    ('sim',),                           # the simulated cell: physics, rendering, demos
    ('suite',),                         # the nodes' logic without rclpy, the keyframe pipeline
    ('training',),                      # datasets, trainer, evaluation through the suite
    ('ros', 'launch'),                  # rclpy shells; the launcher
    ('bench',),                         # benchmarks and the fault probe
    ('nodes', 'cli'),                   # entry points
)
RANK = {name: rank for rank, names in enumerate(LAYERS) for name in names}


def _part(path: Path) -> str:
    relative = path.relative_to(PACKAGE)
    return relative.parts[0].removesuffix('.py')


def _imports(path: Path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f'{node.module}.{a.name}' for a in node.names]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        for name in names:
            parts = name.split('.')
            if parts[0] == 'gnfactor_ros' and len(parts) > 1 and parts[1] in RANK:
                yield node.lineno, parts[1]
                break


def test_every_package_has_a_layer():
    parts = {_part(p) for p in PACKAGE.rglob('*.py')} - {'__init__', '__main__'}
    assert parts <= set(RANK), sorted(parts - set(RANK))


def test_no_import_points_up_or_sideways():
    wrong = []
    for path in sorted(PACKAGE.rglob('*.py')):
        own = _part(path)
        if own not in RANK:
            continue
        for line, target in _imports(path):
            if target != own and RANK[target] >= RANK[own]:
                wrong.append(f'{path.relative_to(PACKAGE.parent)}:{line}: {own} '
                             f'(layer {RANK[own]}) imports {target} (layer {RANK[target]})')
    assert not wrong, '\n'.join(wrong)
