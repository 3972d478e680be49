"""ament_python package gnfactor_ros: `colcon build` on ROS 2 Jazzy, or `pip install -e .`."""

import os

from setuptools import find_packages, setup

PACKAGE = 'gnfactor_ros'
# One executable per node (`ros2 run gnfactor_ros <node>`), all in gnfactor_ros/nodes/.
NODES = ('camera_ingest', 'voxelizer', 'policy', 'linear_motion_executor', 'xarm7_sim',
         'bag_play', 'bag_record', 'suite_monitor')


def data_folder(folder: str) -> list[tuple[str, list[str]]]:
    """Install a top-level data folder, subfolders included, under share/<package>/ (ament)."""
    entries = []
    for directory, _, files in sorted(os.walk(folder)):
        if files:
            entries.append((f'share/{PACKAGE}/{directory}',
                            sorted(os.path.join(directory, name) for name in files)))
    return entries


setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'bench']),
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        *data_folder('config'),
        *data_folder('msgs_doc'),
        *data_folder('bags'),
        *data_folder('models'),
        *data_folder('launch'),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='gnfactor_ros maintainers',
    maintainer_email='maintainers@gnfactor-ros.invalid',
    description='GNFactor keyframe policy, voxelizer, camera ingest and linear-motion executor '
                'nodes for an xArm7 cell.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'gnfactor = gnfactor_ros.cli.main:main',
            *(f'{node} = gnfactor_ros.nodes.{node}:main' for node in NODES),
        ],
    },
)
