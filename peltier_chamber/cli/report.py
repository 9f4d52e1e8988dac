"""``peltier-chamber report``: metrics and figures of a trial bag
(:mod:`peltier_chamber.report`, ``docs/recording.md``)."""
from __future__ import annotations

import os

NAME = 'report'
HELP = 'metrics and figures of a trial bag'


def add_arguments(p) -> None:
    p.add_argument('bag', help='trial bag directory (part_0000/, ... and trial.json)')
    p.add_argument('--out', required=True, help='output directory (created)')
    p.add_argument('--namespace', help='the chamber to report on when the bag holds several')
    p.add_argument('--jobs', type=int, default=min(2, os.cpu_count() or 1),
                   help='processes reading bag parts at once (default: 2, or 1 on one core)')
    p.add_argument('--no-csv', action='store_true',
                   help='skip series.csv (every aligned sample; 200 MB for a 36-day trial)')


def run(args) -> int:
    from ..core.errors import ConfigError
    from ..report import write_report
    if args.jobs < 1:
        raise ConfigError(f'--jobs {args.jobs}: must be at least 1')
    m = write_report(args.bag, args.out, namespace=args.namespace, jobs=args.jobs,
                     csv=not args.no_csv)
    state = 'PARTIAL: ' + '; '.join(m['partial_reasons']) if m['partial'] else 'complete'
    if m['resumes']:
        state += f', resumed {len(m["resumes"])} time(s)'
    if m.get('precondition'):
        state += (f', after {m["precondition"]["duration_s"] / 3600:.2f} h of '
                  'pre-conditioning (not in the metrics)')
    print(f'report: {args.out}/index.html ({m["samples"]:,} samples, {m["duration_h"]:.2f} h, '
          f'{state}): MAE {m["mae"]:.4f} °C, RMSE {m["rmse"]:.4f} °C, R² {m["r2"]:.4f}')
    return 0
