"""``peltier-chamber check-profile``: validate a profile CSV."""
from __future__ import annotations



NAME = 'check-profile'
HELP = ('validate a profile CSV')


def add_arguments(p) -> None:
    p.add_argument('csv')
    p.add_argument('--min-c', type=float, default=-10.0)
    p.add_argument('--max-c', type=float, default=60.0)
    p.add_argument('--max-gap-s', type=float, default=6 * 3600.0)
    p.add_argument('--ambient', type=float, default=20.0)


def run(args) -> int:
    from ..core.profiles import ProfileLimits, load_profile
    limits = ProfileLimits(min_c=args.min_c, max_c=args.max_c, max_gap_s=args.max_gap_s)
    p = load_profile(args.csv, limits)
    print(f'{args.csv}: OK, {p.t_s.size} samples over {p.duration_s / 3600:.2f} h, '
          f'{p.temperature_c.min():.2f} .. {p.temperature_c.max():.2f} °C')
    # authority on the identified model (SPEC.md 3): lowest holdable air at this ambient
    from ..core.config import load_models
    m = load_models()
    lowest = args.ambient - m['G_T'].gain * m['G_Dc'].gain
    if p.temperature_c.min() < lowest + 0.5:
        print(f'  warning: holds below {lowest + 0.5:.1f} °C are at or past the cooling authority '
              f'of the identified chamber at {args.ambient} °C ambient (lowest ~{lowest:.1f} °C)')
    return 0
