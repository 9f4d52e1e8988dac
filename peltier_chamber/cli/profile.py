"""``peltier-chamber profile``: generate a cold-chain trace (seeded)."""
from __future__ import annotations

import math

from ..core.errors import ConfigError

NAME = 'profile'
HELP = ('generate a cold-chain trace (seeded)')


def add_arguments(p) -> None:
    p.add_argument('--out', required=True, help='the CSV to write')
    p.add_argument('--duration-h', type=float, default=24.0,
                   help='length of the trace, h (> 0; at least one logger interval; default 24)')
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--interval-min', type=float, default=5.0,
                   help='logger interval, whole minutes >= 1 (default 5)')
    p.add_argument('--hold-c', type=float, default=4.0, help='chilled hold, °C (default 4)')
    p.add_argument('--ambient', type=float, default=20.0,
                   help='ambient of the loading excursion, °C (default 20)')


def check(args) -> None:
    """Refuse what the generator cannot make, naming the option (before anything is written)."""
    iv = args.interval_min
    if not (math.isfinite(iv) and iv >= 1 and float(iv).is_integer()):
        raise ConfigError(f'--interval-min {iv:g}: must be a whole number of minutes >= 1')
    d = args.duration_h
    if not (math.isfinite(d) and d > 0):
        raise ConfigError(f'--duration-h {d:g}: must be > 0 (hours, e.g. 0.5 or 72)')
    if d * 60.0 < iv:
        raise ConfigError(f'--duration-h {d:g}: shorter than one logger interval '
                          f'(--interval-min {iv:g} = {iv / 60:.3g} h): give at least '
                          f'{iv / 60:.3g} h or a shorter interval')
    for opt, v in (('--hold-c', args.hold_c), ('--ambient', args.ambient)):
        if not math.isfinite(v):
            raise ConfigError(f'{opt} {v}: must be a finite temperature in °C')


def run(args) -> int:
    from ..core.profiles import ProfileLimits, generate_cold_chain, write_profile
    check(args)
    t, v, header = generate_cold_chain(args.duration_h, seed=args.seed,
                                       interval_min=args.interval_min, hold_c=args.hold_c,
                                       ambient_c=args.ambient)
    lim = ProfileLimits()
    lo, hi = float(v.min()), float(v.max())
    if lo < lim.min_c or hi > lim.max_c:
        raise ConfigError(f'--hold-c {args.hold_c:g} / --ambient {args.ambient:g}: the trace '
                          f'spans {lo:.1f} .. {hi:.1f} °C, outside the chamber range '
                          f'[{lim.min_c:g}, {lim.max_c:g}] °C: choose values inside it')
    write_profile(args.out, t, v, header)
    print(f'profile: wrote {args.out} ({t.size} samples, {args.duration_h:g} h)')
    return 0
