"""``peltier-chamber report``: metrics and figures of a trial bag."""
from __future__ import annotations



NAME = 'report'
HELP = ('metrics and figures of a trial bag')


def add_arguments(p) -> None:
    p.add_argument('bag')
    p.add_argument('--out', required=True, help='output directory')


def run(args) -> int:
    from ..report import write_report
    m = write_report(args.bag, args.out)
    print(f'report: {args.out}/index.html ({m["samples"]} samples, {m["duration_h"]:.2f} h): '
          f'MAE {m["mae"]:.4f} °C, RMSE {m["rmse"]:.4f} °C, R^2 {m["r2"]:.4f}')
    return 0
