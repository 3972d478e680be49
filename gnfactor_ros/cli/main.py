"""`gnfactor`: the one user-facing command. Subcommands live in their own modules."""

from __future__ import annotations

import argparse
import logging
import sys

from gnfactor_ros.cli import bag, bench, demo, info, launch, sim, train
from gnfactor_ros.cli import eval as eval_cli      # not `eval`: keep the builtin unshadowed
from gnfactor_ros.runtime import keep_freed_memory

SUBCOMMANDS = {'launch': launch, 'demo': demo, 'info': info, 'bench': bench, 'sim': sim,
               'train': train, 'eval': eval_cli, 'bag': bag}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='gnfactor', description='GNFactor for an xArm7 cell: run, inspect and benchmark.')
    parser.add_argument('-v', '--verbose', action='store_true', help='debug logging')
    parser.add_argument('--torch-threads', type=int, metavar='N',
                        help="torch's intra-op threads for this command (default: torch's, one "
                             'per core); 1 for each of several commands sharing the cores')
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')
    for name, module in SUBCOMMANDS.items():
        module.add_arguments(sub.add_parser(name, help=module.HELP, description=module.HELP))
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.torch_threads is not None:
        if args.torch_threads < 1:
            parser.error(f'--torch-threads {args.torch_threads}: expected >= 1')
        import torch
        # Two evaluations side by side at torch's default of one thread per core each run
        # oversubscribed; the bench's own evaluations set one thread per process.
        torch.set_num_threads(args.torch_threads)
    keep_freed_memory()
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format='%(levelname)s %(name)s: %(message)s')
    try:
        return int(SUBCOMMANDS[args.command].run(args) or 0)
    except (ValueError, KeyError, FileNotFoundError, FileExistsError) as error:
        # Bad input from the user (an existing output included): one clear line, no
        # traceback (use -v for it).
        if args.verbose:
            raise
        print(f'gnfactor {args.command}: error: {error}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
