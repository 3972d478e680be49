"""ament_python package gnfactor_ros: `colcon build` on ROS 2 Jazzy, or `pip install -e .`."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'gnfactor_ros'


def data_folder(folder: str) -> tuple[str, list[str]]:
    """Install a top-level data folder under share/<package>/<folder> (ament layout)."""
    files = [path for path in glob(f'{folder}/*') if '.' in path.split('/')[-1]]
    return (f'share/{PACKAGE}/{folder}', files)


setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'bench']),
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        data_folder('config'),
        data_folder('msgs_doc'),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='gnfactor_ros maintainers',
    maintainer_email='maintainers@gnfactor-ros.invalid',
    description='GNFactor keyframe policy, voxelizer, camera ingest and linear-motion executor '
                'nodes for an xArm7 cell.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'gnfactor = gnfactor_ros.cli.main:main',
        ],
    },
)
