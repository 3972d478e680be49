"""`gnfactor sim`: the simulated xArm7 cell: list its tasks, record scripted demos as bags.

The simulator (MuJoCo, the motion core) is imported when the command runs, not when `gnfactor`
starts, so the other subcommands do not pay for it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = 'the simulated xArm7 cell: list tasks, record scripted demos as rosbag2 bags'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest='sim_command', required=True, metavar='ACTION')
    sub.add_parser('tasks', help='list the tasks, their instructions and variations')
    record = sub.add_parser('record', help='record expert demos, one bag per episode')
    record.add_argument('--task', nargs='+', required=True, metavar='TASK',
                        help="task name(s) or 'all' (see `gnfactor sim tasks`)")
    record.add_argument('--episodes', type=int, required=True, help='episodes per task')
    record.add_argument('--out', type=Path, required=True, help='folder for the bags')
    record.add_argument('--variant', default='train',
                        help='train (default) or a generalization variant: distractor, larger, '
                             'smaller, new_position')
    record.add_argument('--first-seed', type=int, default=0,
                        help='seed of the first episode (episode i uses seed first + i and '
                             'variation seed mod the task\'s variation count)')
    record.add_argument('--no-orbit', action='store_true',
                        help='skip the 19 orbit views (smaller bags without field supervision)')
    record.add_argument('--resume', action='store_true',
                        help='continue a recording into --out that stopped part way: keep its '
                             'complete bags, record the missing and unfinished ones (without '
                             'it an existing bag is refused)')


def _tasks(names: list[str]) -> list[str]:
    from gnfactor_ros.sim.tasks import TASKS
    if names == ['all']:
        return list(TASKS)
    unknown = [n for n in names if n not in TASKS]
    if unknown:
        raise ValueError(f'unknown task(s) {unknown}: expected some of {list(TASKS)} or all')
    return names


def run(args: argparse.Namespace) -> int:
    from gnfactor_ros.sim.cell import SimCell
    from gnfactor_ros.sim.demos import demo_paths, record_demos, refuse_existing
    from gnfactor_ros.sim.tasks import TASKS, VARIANTS, variation_count
    if args.sim_command == 'tasks':
        for name, cls in TASKS.items():
            print(f'{name:18s} {len(cls.variations):2d} variations  "{cls.template}"  '
                  f'{{{", ".join(cls.variations)}}}')
        print(f'{len(TASKS)} tasks, {variation_count()} variations; generalization variants: '
              f'{", ".join(VARIANTS[1:])}')
        return 0
    if args.episodes < 1:
        raise ValueError(f'--episodes {args.episodes}: expected >= 1')
    if args.variant not in VARIANTS:
        raise ValueError(f'--variant {args.variant!r}: expected one of {list(VARIANTS)}')
    tasks = _tasks(args.task)
    if not args.resume:              # refuse before recording anything, for every task
        refuse_existing([p for task in tasks for p in demo_paths(
            task, args.episodes, args.out, variant=args.variant, first_seed=args.first_seed)])
    cell = SimCell(render='none')
    failed = 0
    try:
        for task in tasks:
            results = record_demos(task, args.episodes, args.out, variant=args.variant,
                                   first_seed=args.first_seed, orbit=not args.no_orbit,
                                   cell=cell, resume=args.resume)
            ok = sum(r.success for r in results)
            failed += len(results) - ok
            size = sum(f.stat().st_size for r in results for f in r.bag.iterdir()) / 1e6
            kept = sum(r.recorded_before for r in results)
            resumed = f' ({kept} recorded before)' if kept else ''
            print(f'{task}: {ok}/{len(results)} successful{resumed}, {size:.1f} MB in {args.out}')
    finally:
        cell.close()
    return 1 if failed else 0
