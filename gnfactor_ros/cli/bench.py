"""`gnfactor bench`: the speed table (medians, each case next to a same-run reference)."""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import torch

from gnfactor_ros.bench import faults
from gnfactor_ros.bench.learning import LearningBenchConfig, POLICIES, run_learning_bench, ship
from gnfactor_ros.bench.suite import CASES, run_suite
from gnfactor_ros.bench.timing import BenchSettings
from gnfactor_ros.bench.timing import markdown_table

HELP = ('benchmark voxelizer, attention, policy forward, training step, the node suite '
        '(markdown table); `bench learning`: GNFactor vs PerAct trained and evaluated alike; '
        '`bench faults`: the fault suite (each fault injected, expected vs observed); '
        '`bench precision`: bf16 vs fp32 keyframes on bags, and their speed')
LEARNING = 'learning'
FAULTS = 'faults'
PRECISION = 'precision'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('groups', nargs='*', metavar='GROUP',
                        help=f'run only these groups (default: all of {", ".join(CASES)}); '
                             f'or `{LEARNING}` alone: the learning comparison (flags below); '
                             f'or `{FAULTS}` alone: the fault suite; '
                             f'or `{PRECISION}` alone: bf16 vs fp32 (flags below)')
    parser.add_argument('--configs', nargs='+', default=['paper', 'cpu'],
                        help='model configs for the policy and training rows')
    parser.add_argument('--repeats', type=int, default=5, help='timed repeats per case')
    parser.add_argument('--quick', action='store_true',
                        help='tiny sizes and 1 repeat: checks the suite runs, numbers mean little')
    parser.add_argument('--device', default='cuda' if torch.cuda.is_available() else 'cpu')
    parser.add_argument('--out', type=Path,
                        help='speed and faults: also write the table to this markdown file; '
                             'learning: the run folder (default out/bench_learning)')
    learning = parser.add_argument_group(
        f'{LEARNING}', 'train GNFactor and PerAct on the same demos with the same budget, '
        'evaluate both closed loop and offline, print the side-by-side table; every stage '
        'resumes. Defaults fit a 2-core CPU in about 2 hours; scale by flag on a GPU (e.g. '
        '--config paper --steps 100000 --episodes 25)')
    defaults = LearningBenchConfig()
    learning.add_argument('--bags', type=Path, default=None,
                          help='demo bags folder (default: record --demos-per-task demos of '
                               'every task into OUT/demos, once); precision: the bags to '
                               'compare on (default: the shipped bags/)')
    learning.add_argument('--demos-per-task', type=int, default=defaults.demos_per_task,
                          help='expert demos recorded per task when --bags is not given')
    learning.add_argument('--orbit-demos-per-task', type=int,
                          default=defaults.orbit_demos_per_task,
                          help='of those, how many carry the orbit views that supervise the '
                               'field (seeds 0..M-1; default: all)')
    learning.add_argument('--generalization', nargs='*', default=list(defaults.generalization),
                          help='generalization variants, evaluated on --generalization-seeds')
    learning.add_argument('--generalization-episodes', type=int,
                          default=defaults.generalization_episodes,
                          help='episodes per task and seed for each generalization variant')
    learning.add_argument('--generalization-seeds', type=int, nargs='+',
                          default=list(defaults.generalization_seeds),
                          help='evaluation seeds of the generalization variants')
    learning.add_argument('--curve-every', type=int, default=defaults.curve_every,
                          help='success against steps: every N steps\' checkpoint')
    learning.add_argument('--curve-episodes', type=int, default=defaults.curve_episodes,
                          help='episodes per task for each curve point (0: no curve)')
    learning.add_argument('--config', default=defaults.model_config, help='model config')
    learning.add_argument('--tasks', nargs='+', default=[], help='tasks (default: all)')
    learning.add_argument('--steps', type=int, default=defaults.steps, help='training steps each')
    learning.add_argument('--batch-size', type=int, help='global batch (default: optim)')
    learning.add_argument('--episodes', type=int, default=defaults.episodes,
                          help='closed-loop episodes per task and seed')
    learning.add_argument('--seeds', type=int, nargs='+', default=list(defaults.seeds),
                          help='evaluation seeds')
    learning.add_argument('--variants', nargs='+', default=list(defaults.variants),
                          help='scene variants to evaluate')
    learning.add_argument('--max-steps', type=int, default=defaults.max_steps,
                          help='keyframe steps per episode')
    learning.add_argument('--steps-per-expert-keyframe', type=float,
                          default=defaults.steps_per_expert_keyframe,
                          help="... or this many per keyframe of the episode's expert when more "
                               '(0: --max-steps for every episode)')
    learning.add_argument('--variations', choices=('demos', 'all'), default=defaults.variations,
                          help="closed-loop variations: 'demos' (those the training bags cover) "
                               "or 'all' (unseen instructions too)")
    learning.add_argument('--heldout-per-task', type=int, default=defaults.heldout_per_task,
                          help='held-out demo bags per task for the offline metrics')
    learning.add_argument('--no-instruction-alternatives', action='store_true',
                          help='train each first frame only on its own instruction, not also '
                               'on the other instructions its scene can follow (the default '
                               'where the bags list them: gnfactor sim record)')
    learning.add_argument('--only', nargs='+', choices=POLICIES, default=list(POLICIES),
                          help='run only these policies (one per machine on a shared --out); '
                               'the table comes from the run that finds both done')
    learning.add_argument('--ship', type=Path, metavar='DIR',
                          help='also write deployment checkpoints (no optimizer) of both, their '
                               'logs and the table to DIR (the repository\'s models/cpu/)')
    learning.add_argument('--no-progress', action='store_true', help='no progress bars')
    from gnfactor_ros.bench.precision import DEFAULT_CHECKPOINTS
    precision = parser.add_argument_group(
        f'{PRECISION}', 'every keyframe step of the bags (--bags) predicted by each checkpoint '
        'with fp32 and the bf16 variants: agreement per field, every disagreement with the fp32 '
        'top-2 margin, and the forwards timed interleaved per --configs and --threads')
    precision.add_argument('--checkpoints', nargs='+', default=list(DEFAULT_CHECKPOINTS),
                           help='checkpoints to compare (default: the shipped cpu models)')
    precision.add_argument('--threads', type=int, nargs='+', default=[1, 2],
                           help='torch thread counts the forwards are timed at')
    fault_group = parser.add_argument_group(
        f'{FAULTS}', 'inject each fault of issue 13 (real node processes over DDS on private '
        'ROS domains, or the validator itself), print case | expected | observed | pass and '
        '"N of M pass"; exit 1 when one fails')
    fault_group.add_argument('--cases', nargs='+', default=[], metavar='WORD',
                             help='run only the cases whose name contains one of these words '
                                  '(e.g. e-stop, bag, 7:)')


def run_precision(args: argparse.Namespace) -> int:
    from gnfactor_ros.bench.precision import run_precision as precision_tables
    from gnfactor_ros.paths import share_dir
    from gnfactor_ros.training.cache import list_bags
    bags = list_bags(args.bags or share_dir('bags'))
    text = precision_tables(args.checkpoints, bags, configs=tuple(args.configs),
                            threads=tuple(args.threads), repeats=args.repeats,
                            slow_repeats=min(3, args.repeats), device=args.device,
                            progress=not args.no_progress)
    header = (f'gnfactor bench precision on {platform.machine()}, {os.cpu_count()} cores, '
              f'torch {torch.__version__}, device {args.device}')
    print(f'{header}\n\n{text}')
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(f'{header}\n\n{text}\n')
        print(f'wrote {args.out}')
    return 0


def run_learning(args: argparse.Namespace) -> int:
    config = LearningBenchConfig(
        bags=args.bags, out=args.out or LearningBenchConfig.out, model_config=args.config,
        tasks=tuple(args.tasks),
        steps=args.steps, batch_size=args.batch_size, episodes=args.episodes,
        seeds=tuple(args.seeds), variants=tuple(args.variants), max_steps=args.max_steps,
        steps_per_expert_keyframe=args.steps_per_expert_keyframe,
        variations=args.variations,
        heldout_per_task=args.heldout_per_task, device=args.device,
        instruction_alternatives=not args.no_instruction_alternatives,
        demos_per_task=args.demos_per_task,
        orbit_demos_per_task=args.orbit_demos_per_task, generalization=tuple(args.generalization),
        generalization_episodes=args.generalization_episodes,
        generalization_seeds=tuple(args.generalization_seeds), curve_every=args.curve_every,
        curve_episodes=args.curve_episodes,
        progress=not args.no_progress)
    result = run_learning_bench(config, tuple(args.only))
    if result is None:
        print(f'trained and evaluated {args.only}; the table needs both policies: run again '
              f'without --only on {config.out}')
        return 0
    print(result.table)
    print('wrote ' + ', '.join(str(p) for p in result.paths.values()))
    if args.ship:
        shipped = ship(result, config, args.ship)
        sizes = ', '.join(f'{p.name} {p.stat().st_size / 1e6:.1f} MB' for p in shipped
                          if p.suffix == '.pt')
        print(f'shipped {len(shipped)} files to {args.ship}: {sizes}')
    return 0


def run_faults(args: argparse.Namespace) -> int:
    cases = faults.select(faults.all_cases(), args.cases)
    load, start = os.getloadavg()[0], time.monotonic()
    results = faults.run_faults(cases)
    header = (f'gnfactor bench faults on {platform.machine()}, {os.cpu_count()} cores, load '
              f'average {load:.1f} at the start; {time.monotonic() - start:.0f} s')
    text = f'{header}\n\n{faults.markdown_table(results)}\n\n{faults.count_line(results)}'
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + '\n')
        print(f'wrote {args.out}')
    return 0 if all(r.passed for r in results) else 1


def run(args: argparse.Namespace) -> int:
    if PRECISION in args.groups:
        if args.groups != [PRECISION]:
            raise ValueError(f'groups {args.groups}: `{PRECISION}` runs alone')
        return run_precision(args)
    if FAULTS in args.groups:
        if args.groups != [FAULTS]:
            raise ValueError(f'groups {args.groups}: `{FAULTS}` runs alone')
        return run_faults(args)
    if LEARNING in args.groups:
        if args.groups != [LEARNING]:
            raise ValueError(f'groups {args.groups}: `{LEARNING}` runs alone')
        return run_learning(args)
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
