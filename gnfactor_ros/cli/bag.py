"""`gnfactor bag`: rosbag2 tools the ros2 CLI would provide (it is not available as a wheel)."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = 'rosbag2 tools: reindex a bag whose recorder was killed'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest='bag_command', required=True, metavar='ACTION')
    reindex = sub.add_parser(
        'reindex', help='rebuild the index and metadata.yaml of a bag whose recorder never '
                        'closed it (`ros2 bag reindex`); keeps every complete chunk')
    reindex.add_argument('bag', type=Path, metavar='DIR', help='the rosbag2 folder')


def run(args: argparse.Namespace) -> int:
    from gnfactor_ros.data.bag_reindex import reindex
    print(reindex(args.bag).summary())
    return 0
