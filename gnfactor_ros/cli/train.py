"""`gnfactor train`: demo bags -> dataset cache -> joint GNFactor training (or PerAct baseline).

Multi-GPU: launch the same command through torchrun, one process per GPU; the global batch
(--batch-size) is split evenly over the processes:
    torchrun --nproc_per_node=2 -m gnfactor_ros.cli.main train --config paper --device cuda ...
"""

from __future__ import annotations

import argparse
import functools
from pathlib import Path

import torch

from gnfactor_ros.core.config_loader import field_default
from gnfactor_ros.training.cache import DatasetConfig
from gnfactor_ros.training.trainer import TrainConfig

HELP = ('train GNFactor (or --baseline peract) from demo bags: checkpoints, CSV log, curves and '
        'rendered views under --out; multi-GPU: torchrun --nproc_per_node=2 -m '
        'gnfactor_ros.cli.main train ...')


def add_arguments(parser: argparse.ArgumentParser) -> None:
    # The defaults are the dataclasses' own: the CLI and a TrainConfig built in code agree.
    train = functools.partial(field_default, TrainConfig)
    dataset = functools.partial(field_default, DatasetConfig)
    parser.add_argument('--config', default=dataset('model_config'),
                        help="model config: 'cpu', 'paper' or a path")
    parser.add_argument('--bags', type=Path, required=True,
                        help='folder of demo bags (rosbag2), e.g. bags/')
    parser.add_argument('--out', type=Path, required=True,
                        help='run folder: checkpoints/, train_log.csv, curves.png, renders/')
    parser.add_argument('--cache', type=Path,
                        help='dataset cache folder (default: OUT/cache); reused until the bags '
                             'or the dataset settings change; share it between runs')
    parser.add_argument('--steps', type=int, help='training steps (default: optim.iterations)')
    parser.add_argument('--batch-size', type=int,
                        help='global batch, split over torchrun processes (default: optim)')
    parser.add_argument('--baseline', choices=('peract',),
                        help='peract: the same training with the neural field off')
    parser.add_argument('--device', default='cuda' if torch.cuda.is_available() else 'cpu')
    parser.add_argument('--seed', type=int, default=train('seed'))
    parser.add_argument('--checkpoint-every', type=int, default=train('checkpoint_every'))
    parser.add_argument('--log-every', type=int, default=train('log_every'))
    parser.add_argument('--render-every', type=int, default=train('render_every'),
                        help='render a view through the field every N steps (0: never)')
    parser.add_argument('--rays', type=int, help='rays per sample (default: render section)')
    parser.add_argument('--no-augment', action='store_true', help='no SE(3) augmentation')
    parser.add_argument('--first-step-weight', type=float, default=train('first_step_weight'),
                        help="draw each episode's first keyframe this many times more often "
                             'than the others (1: uniform)')
    parser.add_argument('--teacher', default=dataset('teacher'),
                        help='teacher backend for the feature targets (dataset cache)')
    parser.add_argument('--teacher-model', default=dataset('teacher_model'),
                        help="the teacher's model folder / hub id")
    parser.add_argument('--instruction-alternatives', action='store_true',
                        help="also train on each demo's first frame with the other instructions "
                             "it can follow (bags from `gnfactor sim record` list them; off: "
                             'they cost success with the cpu recipe, bench/RESULTS.md)')
    parser.add_argument('--fresh', action='store_true',
                        help='start from scratch even if OUT/checkpoints/last.pt exists')
    parser.add_argument('--no-progress', action='store_true', help='no progress bars')


def run(args: argparse.Namespace) -> int:
    from gnfactor_ros.model.config import load_config
    from gnfactor_ros.training.pipeline import train_from_bags

    config = TrainConfig(
        model_config=load_config(args.config), out=args.out, steps=args.steps,
        batch_size=args.batch_size, checkpoint_every=args.checkpoint_every,
        log_every=args.log_every, render_every=args.render_every, seed=args.seed,
        device=args.device, baseline=args.baseline or '', num_rays=args.rays,
        augment=not args.no_augment, first_step_weight=args.first_step_weight)
    dataset_config = DatasetConfig(model_config=str(args.config), teacher=args.teacher,
                                   teacher_model=args.teacher_model,
                                   instruction_alternatives=args.instruction_alternatives)
    train_from_bags(config, args.bags, args.cache or args.out / 'cache', dataset_config,
                    resume=not args.fresh, progress=not args.no_progress)
    return 0
