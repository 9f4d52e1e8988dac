"""The ``peltier-chamber`` command (also ``python -m peltier_chamber``).

One module per subcommand: each has ``NAME``, ``HELP``, ``add_arguments(parser)`` and
``run(args) -> int``, and is listed once in ``COMMANDS``. Whatever goes wrong on the operator's
side ends the command with one line on stderr naming what to fix, and exit status 2
(:func:`~peltier_chamber.cli.common.one_line_errors`): a :class:`PeltierChamberError` (bad input,
a refused configuration, a lost link), an ``OSError`` (naming the path), a malformed params file.
Ctrl-C ends it with one line and status 130.
"""
from __future__ import annotations

import argparse
import sys

from . import (check_profile, compare, identify, peltier_curves, profile, report, run,
               simulate, step_test, tune)
from . import plan
from .common import one_line_errors

COMMANDS = (simulate, run, peltier_curves, report, tune, compare, check_profile, step_test,
            identify, profile, plan)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='peltier-chamber', allow_abbrev=False,
                                 description='Peltier climate chamber: simulate, run, tune, '
                                 'identify and report cold-chain trials.')
    sub = ap.add_subparsers(dest='command', required=True)
    for mod in COMMANDS:
        p = sub.add_parser(mod.NAME, help=mod.HELP, allow_abbrev=False)
        mod.add_arguments(p)
        p.set_defaults(func=mod.run)
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return one_line_errors(f'peltier-chamber {args.command}', args.func, args)


if __name__ == '__main__':
    sys.exit(main())
