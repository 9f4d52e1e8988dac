"""``peltier-chamber identify``: FOPDT models from a step-test CSV or bag."""
from __future__ import annotations

from pathlib import Path

from .common import write_json

NAME = 'identify'
HELP = ('FOPDT models from a step-test CSV or bag')


def add_arguments(p) -> None:
    p.add_argument('data')
    p.add_argument('--ambient', type=float, help='ambient °C: also report Omega from D = 0')
    p.add_argument('--json', action='store_true')


def run(args) -> int:
    import numpy as np
    from ..core.errors import DataError
    from ..core.tuning.identification import identify_step_test
    path = Path(args.data)
    if path.is_dir():                      # a bag of a step test (or of any trial)
        from ..recording.step_test_bag import read_step_test_bag
        col = read_step_test_bag(path)
        data = col['time_s']
    else:
        lines = [ln for ln in path.read_text().splitlines() if ln and not ln.startswith('#')]
        header = [c.strip() for c in lines[0].split(',')]
        missing = [c for c in ('time_s', 'duty', 'face_c', 'air_c') if c not in header]
        if missing:
            raise DataError(f'{path}: missing column(s) {missing}; header is {header}')
        try:
            data = np.array([[float(c) for c in ln.split(',')] for ln in lines[1:]])
        except ValueError as exc:
            raise DataError(f'{path}: non-numeric cell ({exc})') from None
        col = {name: data[:, header.index(name)]
               for name in ('time_s', 'duty', 'face_c', 'air_c')}
    fits = identify_step_test(col['time_s'], col['duty'], col['face_c'], col['air_c'])
    out = {}
    for model, by_method in fits.items():
        for method, fit in by_method.items():
            row = {'gain': fit.model.gain, 'tau_min': fit.model.tau_min,
                   'dead_time_min': fit.model.dead_time_min, 'rmse': fit.rmse}
            if model == 'G_D' and args.ambient is not None:
                # the paper's Omega: °C of face per unit duty from the D = 0 (ambient) state
                tail = col['face_c'][-max(len(data) // 10, 3):].mean()
                row['omega_from_d0'] = (tail - args.ambient) / col['duty'][-1]
            out.setdefault(model, {})[method] = row
    if args.json:
        write_json(out, '-')
        return 0
    for model, by_method in out.items():
        for method, row in by_method.items():
            extra = f", Omega from D=0 {row['omega_from_d0']:.2f}" if 'omega_from_d0' in row else ''
            print(f"{model} {method:13s} gain {row['gain']:9.4f}  tau {row['tau_min']:7.2f} min  "
                  f"L {row['dead_time_min']:5.2f} min  rmse {row['rmse']:.3f}{extra}")
    return 0
