"""`gnfactor bench`: the speed table (medians, each case next to a same-run reference)."""

from __future__ import annotations

import argparse
import os
import platform
from pathlib import Path

import torch

from gnfactor_ros.bench.suite import BenchSettings, CASES, run_suite
from gnfactor_ros.bench.timing import markdown_table

HELP = 'benchmark voxelizer, attention, policy forward and training step (markdown table)'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('groups', nargs='*', metavar='GROUP',
                        help=f'run only these groups (default: all of {", ".join(CASES)})')
    parser.add_argument('--configs', nargs='+', default=['paper', 'cpu'],
                        help='model configs for the policy and training rows')
    parser.add_argument('--repeats', type=int, default=5, help='timed repeats per case')
    parser.add_argument('--quick', action='store_true',
                        help='tiny sizes and 1 repeat: checks the suite runs, numbers mean little')
    parser.add_argument('--device', default='cuda' if torch.cuda.is_available() else 'cpu')
    parser.add_argument('--out', type=Path, help='also write the table to this markdown file')


def run(args: argparse.Namespace) -> int:
    if args.repeats < 1:
        raise ValueError(f'--repeats {args.repeats}: expected >= 1')
    unknown = sorted(set(args.groups) - set(CASES))
    if unknown:
        raise ValueError(f'unknown benchmark group(s) {unknown}: expected some of {list(CASES)}')
    settings = BenchSettings(configs=tuple(args.configs),
                             repeats=1 if args.quick else args.repeats,
                             slow_repeats=1 if args.quick else min(3, args.repeats),
                             quick=args.quick, device=args.device)
    rows = run_suite(settings, tuple(args.groups))
    header = (f'gnfactor bench on {platform.machine()}, {os.cpu_count()} cores, '
              f'torch {torch.__version__}, {torch.get_num_threads()} threads, '
              f'device {settings.device}; medians of {settings.repeats} runs')
    table = markdown_table(rows)
    print(header)
    print(table)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(f'{header}\n\n{table}\n')
        print(f'wrote {args.out}')
    return 0
