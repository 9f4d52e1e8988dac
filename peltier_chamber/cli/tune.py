"""``peltier-chamber tune``: Table 6 from config/models.yaml."""
from __future__ import annotations


from .common import write_json

NAME = 'tune'
HELP = ('Table 6 from config/models.yaml')


def add_arguments(p) -> None:
    p.add_argument('--models', help='models YAML (default config/models.yaml)')
    p.add_argument('--json', action='store_true')


def run(args) -> int:
    from ..core.config import load_models
    from ..core.tuning.rules import METHODS, tune_all
    table = tune_all(load_models(args.models))
    if args.json:
        write_json({loop: {m: t.in_unit(60.0) for m, t in methods.items()}
                     for loop, methods in table.items()}, '-')
        return 0
    print('Table 6: initial settings from config/models.yaml (times in minutes)')
    print(f'{"loop":5s} {"method":6s} ' + ' '.join(f'{k:>8s}' for k in
          ('kp', 'ti', 'td', 'lambda', 'mu', 'eta', 'kb', 'nu')))
    for loop, methods in table.items():
        for m in METHODS:
            vals = methods[m].in_unit(60.0).values()
            print(f'{loop:5s} {m:6s} ' + ' '.join(f'{v:8.3f}' for v in vals))
    return 0
