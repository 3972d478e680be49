"""`gnfactor eval`: closed-loop success on the simulated cell, offline keyframe metrics on bags.

    gnfactor eval --checkpoint RUN/checkpoint.pt --out out/eval
    gnfactor eval --expert --tasks push_button --episodes 5 --seeds 0     # reference ceiling
    gnfactor eval --do-nothing                                          # reference floor

Writes results.md (the table), results.yaml / results.json (every episode) and success.png.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path
from typing import TYPE_CHECKING

import torch

from gnfactor_ros.model.policy import PRECISIONS, TRANSLATION_DECODES
from gnfactor_ros.sim.tasks import TASKS, VARIANTS

if TYPE_CHECKING:
    from gnfactor_ros.training.eval_report import EvalResults

HELP = ('evaluate a checkpoint closed loop on the simulated cell (per-task success over seeds) '
        'and offline on held-out bags')
LOG = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument('--checkpoint', type=Path, help='checkpoint written by gnfactor train')
    which.add_argument('--expert', action='store_true',
                       help='reference: the scripted expert (offline: the bags\' own keyframes)')
    which.add_argument('--do-nothing', action='store_true',
                       help='reference: a policy that never moves')
    parser.add_argument('--tasks', nargs='+', default=list(TASKS), choices=sorted(TASKS),
                        help='tasks to evaluate (default: all)')
    parser.add_argument('--episodes', type=int, default=25,
                        help='episodes per task and seed (the paper: 25)')
    parser.add_argument('--seeds', type=int, nargs='+', default=[0, 1, 2],
                        help='evaluation seeds (mean and std are over these)')
    parser.add_argument('--variants', nargs='+', default=['train'], choices=VARIANTS,
                        help='scene variants, reported separately (generalization)')
    parser.add_argument('--demo-variations', type=Path, metavar='BAGS',
                        help='cycle only the variations these demo bags cover (e.g. the '
                             'training bags: instructions the policy was trained on); default: '
                             'every variation of each task')
    parser.add_argument('--max-steps', type=int, default=25, help='keyframe steps per episode')
    # training.evaluate.STEPS_PER_EXPERT_KEYFRAME (not imported here: the parser stays light).
    parser.add_argument('--steps-per-expert-keyframe', type=float, default=1.25,
                        help="... or this many per keyframe of the episode's expert when more "
                             '(0: --max-steps for every episode)')
    parser.add_argument('--bags', type=Path,
                        help='held-out demo bag or folder of bags for offline keyframe metrics')
    parser.add_argument('--device', default='cuda' if torch.cuda.is_available() else 'cpu')
    parser.add_argument('--precision', choices=PRECISIONS, default='fp32',
                        help="network precision (bf16: the encoder's first conv; AMX on CPU)")
    parser.add_argument('--translation-decode', choices=TRANSLATION_DECODES,
                        default='local_mean',
                        help="the keyframe inside its voxel: the centre, or moved by the Q "
                             "distribution's 3x3x3 mean (local_mean)")
    parser.add_argument('--gripper-clearance', action=argparse.BooleanOptionalAction,
                        default=False,
                        help='send the most likely keyframe near the argmax whose gripper '
                             'clears the table, not an argmax the planner would refuse at every '
                             'remaining step (off: more forced contacts, bench/RESULTS.md)')
    parser.add_argument('--against', type=Path, metavar='RESULTS',
                        help="an earlier evaluation of the same episodes (its folder or "
                             "results.json): append the paired, episode-by-episode comparison")
    parser.add_argument('--first-keyframes', type=int, default=0, metavar='LAYOUTS',
                        help='instead of the closed loop: on LAYOUTS evaluation layouts per '
                             'task (seed 0\'s), every variation\'s first keyframe, and whether '
                             'it went to its own instruction\'s target or another\'s '
                             '(training/first_keyframes.py); writes first_keyframes.md/.json')
    parser.add_argument('--out', type=Path, default=Path('out/eval'), help='output folder')
    parser.add_argument('--no-progress', action='store_true', help='no progress bars')


def load_results(path: Path) -> EvalResults:
    """An evaluation written by write_report: its folder or its results.json."""
    import json
    from gnfactor_ros.training.eval_report import EvalResults
    file = path / 'results.json' if path.is_dir() else path
    if not file.is_file():
        raise FileNotFoundError(f'--against {path}: no {file}; expected an evaluation folder '
                                'or its results.json')
    return EvalResults.from_dict(json.loads(file.read_text()))


def run(args: argparse.Namespace) -> int:
    from gnfactor_ros.training.eval_report import write_report
    from gnfactor_ros.training.evaluate import (BagExpertPredictor, CheckpointPolicy,
                                                DoNothingPolicy, evaluate, ScriptedExpertPolicy)
    progress = not args.no_progress
    if args.expert:
        factory, predictor, title = ScriptedExpertPolicy, BagExpertPredictor(), 'scripted expert'
    elif args.do_nothing:
        factory, predictor, title = DoNothingPolicy, None, 'do-nothing policy'
    else:
        predictor = CheckpointPolicy(args.checkpoint, args.device, precision=args.precision,
                                     translation_decode=args.translation_decode,
                                     gripper_clearance=args.gripper_clearance)

        def factory(cell):
            return predictor
        title = predictor.described
    baseline = None
    if args.against is not None:                      # read before hours of evaluation
        baseline = load_results(args.against)
    variations = None
    if args.demo_variations is not None:
        from gnfactor_ros.suite.bag_play_plan import bag_sequence, resolve_bag
        from gnfactor_ros.training.evaluate import demo_variations
        variations = demo_variations(bag_sequence(resolve_bag(str(args.demo_variations))))
        print(f'variations of the demo bags in {args.demo_variations}: {variations}')
    if args.first_keyframes:
        return run_first_keyframes(args, factory, title, variations)
    print(f'evaluating {title}: {len(args.tasks)} tasks x {args.episodes} episodes x '
          f'{len(args.seeds)} seeds x variants {args.variants}')
    results = evaluate(factory, tasks=args.tasks, episodes_per_task=args.episodes,
                       seeds=args.seeds, variants=args.variants, max_steps=args.max_steps,
                       steps_per_expert_keyframe=args.steps_per_expert_keyframe,
                       progress=progress, variations=variations)
    offline = None
    if args.bags is not None:
        if predictor is None:
            print('offline metrics: skipped (the do-nothing policy predicts no keyframes)')
        else:
            from gnfactor_ros.suite.bag_play_plan import bag_sequence, resolve_bag
            from gnfactor_ros.training.evaluate import offline_metrics
            bags = bag_sequence(resolve_bag(str(args.bags)))
            offline = offline_metrics(predictor, bags, progress=progress)
    paths = write_report(results, args.out, title=f'Closed-loop evaluation: {title}',
                         offline=offline, extra={'policy': title})
    if baseline is not None:
        from gnfactor_ros.training.eval_compare import paired_comparison, paired_markdown
        rows = paired_comparison(baseline, results)
        with paths['md'].open('a') as md:
            md.write(f'\n## Paired against {args.against}\n\n'
                     + paired_markdown(rows, str(args.against), 'this evaluation'))
    print(paths['md'].read_text())
    print('wrote ' + ', '.join(str(p) for p in paths.values()))
    return 0


def run_first_keyframes(args: argparse.Namespace, factory, title: str, variations) -> int:
    """--first-keyframes: the first-keyframe choices on seed 0's first LAYOUTS layouts."""
    import json
    from gnfactor_ros.sim.cell import SimCell
    from gnfactor_ros.training.evaluate import episode_seed
    from gnfactor_ros.training.first_keyframes import (choices_json, choices_markdown,
                                                       first_keyframe_choices)
    if args.first_keyframes < 0:
        raise SystemExit(f'--first-keyframes {args.first_keyframes}: expected >= 1 layouts')
    cell = SimCell(render='front' if getattr(factory, 'needs_images', True) else 'none')
    try:
        choices = first_keyframe_choices(
            factory(cell), cell, tasks=args.tasks,
            layouts=[episode_seed(0, e) for e in range(args.first_keyframes)],
            variations=variations, progress=not args.no_progress)
    finally:
        cell.close()
    args.out.mkdir(parents=True, exist_ok=True)
    table = choices_markdown(choices, title)
    (args.out / 'first_keyframes.md').write_text(table)
    (args.out / 'first_keyframes.json').write_text(json.dumps(choices_json(choices), indent=1))
    print(table)
    print(f'wrote {args.out / "first_keyframes.md"}, {args.out / "first_keyframes.json"}')
    return 0
