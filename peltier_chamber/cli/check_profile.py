"""``peltier-chamber check-profile``: validate a profile CSV and check it against the chamber's
authority at an ambient (``core/plant/authority.py`` on the physical plant of
``config/plant.yaml``): the lowest and highest holdable air temperature, the fastest warming
and cooling near the profile's temperatures, and every part of the profile beyond them, with
times and by how much. A profile beyond the authority is still valid (exit 0); ``--strict``
makes it exit 1."""
from __future__ import annotations

import math

NAME = 'check-profile'
HELP = 'validate a profile CSV and check it against the chamber\'s authority'


def add_arguments(p) -> None:
    p.add_argument('csv')
    p.add_argument('--min-c', type=float, default=-10.0,
                   help='lowest temperature a line may hold, degC (default -10: the range run '
                   'and simulate accept)')
    p.add_argument('--max-c', type=float, default=60.0,
                   help='highest temperature a line may hold, degC (default 60)')
    p.add_argument('--max-gap-s', type=float, default=6 * 3600.0,
                   help='longest time between two lines, s (default 6 h: a longer one is '
                   'refused as a logger that stopped)')
    p.add_argument('--ambient', type=float, default=20.0, help='room temperature, degC')
    p.add_argument('--load-kg', type=float, default=0.0,
                   help='product in the chamber (slows the rates, not the floor)')
    p.add_argument('--window-min', type=float, default=30.0,
                   help='window of the rate check, minutes (default 30)')
    p.add_argument('--face-max-c', type=float, default=None,
                   help='face limit of the ceiling and the warming rates, degC (default 60, '
                   'the hardware\'s face reference limit under its 65 degC interlock; inf: the '
                   'simulated plant at full heating)')
    p.add_argument('--interpolation', choices=('linear', 'hold'), default='linear')
    p.add_argument('--strict', action='store_true', help='exit 1 when beyond the authority')
    p.add_argument('--no-bound', action='store_true',
                   help='skip the tracking bound (the plan on the identified model: about 1 s '
                   'per simulated day here)')
    p.add_argument('--json', action='store_true')


def _h(t_s: float) -> str:
    return f'{t_s / 3600:.2f} h'


def run(args) -> int:
    from ..core.errors import ConfigError
    from ..core.plant.authority import (HARDWARE_FACE_MAX_C, chamber_authority,
                                        profile_beyond_authority)
    from ..core.plant.physical_plant import load_plant_params, steady_state
    from ..core.profiles import ProfileLimits, load_profile
    limits = ProfileLimits(min_c=args.min_c, max_c=args.max_c, max_gap_s=args.max_gap_s)
    p = load_profile(args.csv, limits)
    if not (math.isfinite(args.load_kg) and args.load_kg >= 0):
        raise ConfigError(f'--load-kg {args.load_kg}: must be a finite mass >= 0')
    face_max = HARDWARE_FACE_MAX_C if args.face_max_c is None else args.face_max_c
    if math.isnan(face_max) or face_max <= args.ambient:
        raise ConfigError(f'--face-max-c {face_max:g}: must be a face limit above the ambient '
                          f'({args.ambient:g} °C)')
    params = load_plant_params(load_mass_kg=args.load_kg)
    a = chamber_authority(params, args.ambient, window_s=args.window_min * 60.0,
                          face_max_c=face_max)
    beyond = profile_beyond_authority(p, a, interpolation=args.interpolation)
    full_cool = steady_state(params, -1.0, args.ambient).air_c
    lo_t, hi_t = float(p.temperature_c.min()), float(p.temperature_c.max())
    near = sorted({round(v, 1) for v in (lo_t, float(p.temperature_c.mean()), hi_t)})

    def held(t):
        return bool(a.lowest_c <= t <= a.highest_c)
    bound = None
    if not args.no_bound:        # the best tracking the identified chamber can do (the plan)
        from ..core.planning.planner import PlanParams, plan_profile
        from ..core.playback import PreconditionParams
        plan = plan_profile(p, params=PlanParams(ambient_c=args.ambient),
                            interpolation=args.interpolation)
        # and with the start announced, as a pre-conditioned trial (the default) announces it
        lead_s = PreconditionParams().lead_s
        warned = plan_profile(p, params=PlanParams(ambient_c=args.ambient, lead_s=lead_s),
                              interpolation=args.interpolation)
        bound = {'bound_mae': plan.bound_mae_c, 'bound_max': plan.bound_max_c,
                 'infeasible_segments': len(plan.infeasible),
                 'warned_lead_s': lead_s, 'warned_mae': warned.bound_mae_c,
                 'warned_max': warned.bound_max_c}
    if args.json:
        from .common import write_json
        write_json({
            'profile': {'path': str(args.csv), 'samples': int(p.t_s.size),
                        'duration_h': p.duration_s / 3600, 'min_c': lo_t, 'max_c': hi_t},
            'authority': {'ambient_c': args.ambient, 'load_kg': args.load_kg,
                          'lowest_c': a.lowest_c, 'floor_duty': a.floor_duty,
                          'full_cooling_c': full_cool, 'highest_c': a.highest_c,
                          'ceiling_duty': a.ceiling_duty,
                          'face_max_c': None if math.isinf(face_max) else face_max,
                          'window_min': args.window_min,
                          'rates': [{'air_c': t, 'holdable': held(t),
                                     'warming_c_per_h': float(a.rate_at(t, True))
                                     if held(t) else None,
                                     'cooling_c_per_h': float(a.rate_at(t, False))
                                     if held(t) else None}
                                    for t in near]},
            'beyond': [{'kind': e.kind, 'start_h': e.start_s / 3600, 'end_h': e.end_s / 3600,
                        'worst_h': e.worst_s / 3600, 'worst_c': e.worst_c} for e in beyond],
            'bound': bound},
            '-')
    else:
        print(f'{args.csv}: a valid profile, {p.t_s.size} samples over '
              f'{p.duration_s / 3600:.2f} h, {lo_t:.2f} .. {hi_t:.2f} °C')
        print(f'chamber authority at {args.ambient:g} °C ambient (physical plant, '
              f'load {args.load_kg:g} kg):')
        ceiling = ('full heating' if a.ceiling_duty >= 1.0 else
                   f'duty {a.ceiling_duty:+.2f}, the face at its {face_max:g} °C limit')
        print(f'  holdable air {a.lowest_c:.2f} .. {a.highest_c:.2f} °C (the floor at duty '
              f'{a.floor_duty:+.2f}; full cooling holds {full_cool:.2f} °C; the ceiling at '
              f'{ceiling})')
        for t in near:
            if not held(t):
                edge = 'below the floor' if t < a.lowest_c else 'above the ceiling'
                print(f'  {t:6.1f} °C is {edge}: the chamber cannot hold it at '
                      f'{args.ambient:g} °C ambient')
                continue
            print(f'  from a hold at {t:6.1f} °C: fastest warming '
                  f'{a.rate_at(t, True):+6.1f} °C/h, cooling {a.rate_at(t, False):+6.1f} °C/h '
                  f'(mean over {args.window_min:g} min)')
        if bound is not None:
            print(f'  tracking bound on the identified model (Table 5, the plan): MAE '
                  f'{bound["bound_mae"]:.3f} °C, max {bound["bound_max"]:.2f} °C, '
                  f'{bound["infeasible_segments"]} segment(s) no controller can follow, with '
                  f'no warning of the start; MAE {bound["warned_mae"]:.3f} °C, max '
                  f'{bound["warned_max"]:.2f} °C with the start announced '
                  f'{bound["warned_lead_s"] / 60:g} min ahead, as a pre-conditioned trial '
                  'announces it (peltier-chamber plan [--lead-s S] for the trajectories)')
            print('  (the authority and the parts beyond it are the physical plant\'s; the bound '
                  'is the identified FOPDT model\'s, linear in the duty and with its dead '
                  'times: the two can differ on what a chamber can follow)')
        if not beyond:
            print('  the whole profile is within the authority')
        else:
            print(f'  warning: {len(beyond)} part(s) of the profile beyond the authority:')
            for e in beyond[:20]:
                unit = '°C' if e.kind in ('below floor', 'above ceiling') else \
                    f'°C in {args.window_min:g} min'
                print(f'    {_h(e.start_s):>9} .. {_h(e.end_s):<9} {e.kind:16s} by up to '
                      f'{e.worst_c:.2f} {unit} (at {_h(e.worst_s)})')
            if len(beyond) > 20:
                print(f'    ... and {len(beyond) - 20} more (--json lists all)')
        segs = bound['infeasible_segments'] if bound is not None else 0
        if beyond:
            verdict = f'the chamber cannot follow {len(beyond)} part(s) of this profile'
        elif segs:
            verdict = 'within the chamber\'s authority, but not to the letter'
        else:
            verdict = 'the chamber can hold and follow the whole profile'
        print(f'verdict at {args.ambient:g} °C ambient: {verdict}'
              + (f' (the plan finds {segs} segment(s) no controller can follow on the '
                 'identified model)' if segs else '')
              + ('; --strict makes that exit 1' if beyond and not args.strict else ''))
    return 1 if (beyond and args.strict) else 0
