"""``peltier-chamber profile``: generate a cold-chain trace (seeded)."""
from __future__ import annotations



NAME = 'profile'
HELP = ('generate a cold-chain trace (seeded)')


def add_arguments(p) -> None:
    p.add_argument('--out', required=True)
    p.add_argument('--duration-h', type=float, default=24.0)
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--interval-min', type=float, default=5.0)
    p.add_argument('--hold-c', type=float, default=4.0)
    p.add_argument('--ambient', type=float, default=20.0)


def run(args) -> int:
    from ..core.profiles import generate_cold_chain, write_profile
    t, v, header = generate_cold_chain(args.duration_h, seed=args.seed,
                                       interval_min=args.interval_min, hold_c=args.hold_c,
                                       ambient_c=args.ambient)
    write_profile(args.out, t, v, header)
    print(f'profile: wrote {args.out} ({t.size} samples, {args.duration_h} h)')
    return 0
