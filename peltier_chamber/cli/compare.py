"""``peltier-chamber compare``: Table 7: every tuning on the paper's step tests."""
from __future__ import annotations


from .common import write_json

NAME = 'compare'
HELP = ('Table 7: every tuning on the paper\'s step tests')


def add_arguments(p) -> None:
    p.add_argument('--models', help='models YAML (default config/models.yaml)')
    p.add_argument('--plant', default='fopdt', choices=['fopdt', 'physical'],
                   help='fopdt (default): the identified plant the paper compared on; physical: eqs 12-16')
    p.add_argument('--air-filter-s', type=float,
                   help='air measurement filter, s (default: the controller\'s, '
                   'config/controllers.yaml)')
    p.add_argument('--smith', action='store_true',
                   help='with the Smith predictors (default: without, as Table 7 was computed)')
    p.add_argument('--json', action='store_true')


def run(args) -> int:
    from ..core.config import cascade_params, load_models
    from ..core.tuning.compare import PAPER_TABLE7, indices_for
    models = load_models(args.models)
    sets = [('ZN', 'baseline-zn'), ('CC', 'baseline-cc'), ('CHR', 'baseline-chr'),
            ('AMIGO', 'baseline-amigo'), ('SIMC', 'baseline-simc'), ('MDPM', 'baseline-mdpm'),
            ('FINAL', 'optimized')]
    # Table 7 compares the rules' PIDs as such: the loops without the Smith predictor (its
    # figures are reproduced that way, not with it; see core/tuning/compare.py), with the
    # controller's measurement filter as configured unless --air-filter-s says otherwise.
    extra = {} if args.air_filter_s is None else {'air_filter_s': args.air_filter_s}
    out = {}
    for key, name in sets:
        params = cascade_params(name, models=models, smith_predictor=args.smith, **extra)
        out[key] = indices_for(params, args.plant)
    if args.json:
        write_json({k: {'ours': v, 'paper': PAPER_TABLE7[k]} for k, v in out.items()}, '-')
        return 0
    print('Table 7: +40 °C and -10 °C air steps, 2 h each, summed (time in min; TV on the '
          'duty in %, and TVf on the face reference in °C)')
    print(f'{"set":6s}' + ''.join(f'{k:>22s}' for k in ('ISE ours/paper', 'IAE ours/paper',
                                                       'ITAE ours/paper', 'TV ours/paper'))
          + f'{"TVf ours":>10s}')
    for key, v in out.items():
        p = PAPER_TABLE7[key]
        print(f'{key:6s}' + ''.join(f'{v[k]:11.1f}/{p[k]:10.1f}' for k in ('ise', 'iae', 'itae', 'tv'))
              + f'{v["tv_face_ref"]:10.1f}')
    return 0
