"""`gnfactor launch PROFILE`: start the node suite (replay, sim or real) and summarize the run."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import yaml

from gnfactor_ros.launch.launcher import handle_stop_signals, Launcher
from gnfactor_ros.launch.profiles import load_profile, Profile, PROFILES
from gnfactor_ros.launch.summary import format_summary, plot_summary
from gnfactor_ros.core.params import load_node_config

HELP = ('start the node suite as separate processes: replay (a shipped bag drives it open loop), '
        'sim (closed loop on the simulated cell) or real (cameras and arm from outside)')


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('profile', help=f'one of {", ".join(PROFILES)}, or a profile .yaml')
    parser.add_argument('--set', action='append', default=[], metavar='NODE.PARAM=VALUE',
                        help='override a node parameter (repeatable), e.g. policy.device=cuda')
    parser.add_argument('--bag', help='replay: the bag or folder of bags to play '
                                      '(default: the shipped bags/)')
    parser.add_argument('--checkpoint', help='policy checkpoint (default: config/policy.yaml)')
    parser.add_argument('--out', type=Path, default=Path('runs/launch'),
                        help='run folder: summary.yaml and the nodes\' ROS logs')
    parser.add_argument('--domain-id', type=int,
                        default=int(os.environ.get('ROS_DOMAIN_ID', '0')),
                        help='ROS_DOMAIN_ID of the run (default: $ROS_DOMAIN_ID or 0)')
    parser.add_argument('--timeout', type=float, default=None,
                        help='stop everything after this many seconds (default: none)')


def check_replay_bags(profile: Profile) -> list[str]:
    """Before any node starts: BadBag (one line) when bag_play's bag, or every bag of its
    folder, is bad; else a line per bad bag of the folder, which the nodes skip."""
    if 'bag_play' not in profile.nodes:
        return []
    from gnfactor_ros.data.bag_check import refuse_if_none_readable, split_bad
    from gnfactor_ros.suite.bag_play_plan import BagPlayConfig, bag_sequence, resolve_bag
    config = load_node_config(BagPlayConfig, 'bag_play', profile.nodes['bag_play'])
    paths = bag_sequence(resolve_bag(config.bag))
    good, bad = split_bad(paths)
    refuse_if_none_readable(paths, bad)
    return [f'{error} (skipped: {len(good)} of {len(paths)} bags play)' for error in bad]


def run(args: argparse.Namespace) -> int:
    handle_stop_signals()        # Ctrl-C, SIGTERM and SIGHUP all stop every node in order
    overrides = list(args.set)
    profile = load_profile(args.profile)
    if args.bag:
        overrides += [f'{node}.bag={args.bag}' for node in ('bag_play', 'suite_monitor')
                      if node in profile.nodes]
    if args.checkpoint:
        overrides.append(f'policy.checkpoint={args.checkpoint}')
    summary_path = args.out.resolve() / 'summary.yaml'
    if 'suite_monitor' in profile.nodes:
        overrides.append(f'suite_monitor.summary_path={summary_path}')
    profile = load_profile(args.profile, overrides)
    skipped = check_replay_bags(profile)
    if summary_path.exists():
        summary_path.unlink()
    launcher = Launcher(profile, domain_id=args.domain_id, log_dir=args.out.resolve() / 'ros')
    print(f'[launch] profile {profile.name}: {profile.description}', flush=True)
    for line in skipped:
        print(f'[launch] bad bag: {line}', flush=True)
    result = launcher.run(timeout_s=args.timeout)
    if summary_path.is_file():
        summary = yaml.safe_load(summary_path.read_text())
        plot = plot_summary(summary, summary_path.with_suffix('.png'))
        try:
            print(format_summary(summary), flush=True)
            print(f'[launch] summary: {summary_path}' + (f', {plot}' if plot else ''),
                  flush=True)
        except OSError:
            pass            # the terminal is gone (SIGHUP): the summary is in the file anyway
    return result.exit_code
