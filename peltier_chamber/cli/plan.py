"""``peltier-chamber plan PROFILE``: the best tracking the identified chamber can do on a trace.

The bound of an LP over the trace on the Table 5 model (``docs/tracking.md``): MAE and max
error, the infeasible segments, the planned face and air trajectories (``--json``, ``--png``).
"""
from __future__ import annotations

import math

from ..core.errors import ConfigError

NAME = 'plan'
HELP = ('the best tracking the identified chamber can do on a profile (the bound), its planned '
        'trajectories and the infeasible segments')


def add_arguments(p) -> None:
    p.add_argument('profile', help='profile CSV (time_s,temperature_c or timestamp,...)')
    p.add_argument('--models', default=None,
                   help='models YAML (default: config/models.yaml, Table 5)')
    p.add_argument('--ambient', type=float, default=20.0, help='ambient temperature, degC')
    p.add_argument('--step-s', type=float, default=60.0, help='grid step of the plan, s')
    p.add_argument('--window-h', type=float, default=6.0,
                   help='window length, h (0: one LP over the whole trace)')
    p.add_argument('--overlap-h', type=float, default=1.0, help='window overlap, h')
    p.add_argument('--threshold', type=float, default=0.2,
                   help='|error| above which a segment is infeasible, degC')
    p.add_argument('--start', choices=('settled', 'rest'), default='settled',
                   help='settled at the first reference (pre-conditioned) or from rest')
    p.add_argument('--lead-s', type=float, default=0.0,
                   help='warning of the start, s: the plan may move the air this long before '
                   'the trace (held at its first value, not scored), as a pre-conditioned '
                   'trial announces its start (1200 s); 0: no warning, the bound as quoted')
    p.add_argument('--polarity', choices=('shared', 'exclusive'), default='shared',
                   help='shared: heating and cooling share the H-bridge within a step '
                   '(the bound); exclusive: one polarity per step')
    p.add_argument('--interpolation', choices=('linear', 'hold'), default='linear')
    p.add_argument('--face-min', type=float, default=-15.0)
    p.add_argument('--face-max', type=float, default=165.0)
    p.add_argument('--json', nargs='?', const='-', default=None, metavar='FILE',
                   help='JSON to stdout (or FILE): bound_mae, bound_max, infeasible, '
                   'trajectories')
    p.add_argument('--no-trajectories', action='store_true',
                   help='--json without the trajectories (the bound and the segments only)')
    p.add_argument('--png', default=None, metavar='FILE', help='plot of the plan (PNG)')


def _png(plan, path: str) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    h = plan.t_s / 3600.0
    fig, (ax1, ax2, ax3) = plt.subplots(3, 1, figsize=(11, 8), sharex=True,
                                        gridspec_kw={'height_ratios': [3, 2, 1.3]})
    ax1.plot(h, plan.reference_c, 'k-', lw=1.0, label='reference')
    ax1.plot(h, plan.air_c, 'C0-', lw=1.0, label='planned air (bound)')
    for s in plan.infeasible:
        ax1.axvspan(s.start_s / 3600, max(s.end_s, s.start_s + plan.params.step_s) / 3600,
                    color='C3', alpha=0.2, lw=0)
    ax1.set_ylabel('air (°C)')
    lead = plan.params.lead_planned_s
    ax1.set_title(f'plan: bound MAE {plan.bound_mae_c:.3f} °C, max {plan.bound_max_c:.2f} °C, '
                  f'{len(plan.infeasible)} infeasible segment(s) (shaded)'
                  + (f'; the start announced {lead / 60:g} min ahead' if lead else ''))
    ax1.legend(loc='upper right')
    ax2.plot(h, plan.face_c, 'C1-', lw=1.0)
    ax2.set_ylabel('planned face (°C)')
    ax3.plot(h, plan.duty, 'C2-', lw=0.8)
    ax3.set_ylabel('duty')
    ax3.set_xlabel('time (h)')
    for ax in (ax1, ax2, ax3):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


_OPTIONS = {'step_s': '--step-s', 'ambient_c': '--ambient', 'face_min_c': '--face-min',
            'face_max_c': '--face-max', 'threshold_c': '--threshold', 'window_s': '--window-h',
            'overlap_s': '--overlap-h', 'lead_s': '--lead-s'}


def run(args) -> int:
    from ..core.config import load_models
    from ..core.planning import PlanParams, plan_profile
    from ..core.profiles import load_profile
    from .common import write_json
    profile = load_profile(args.profile)
    models = load_models(args.models)
    try:
        params = PlanParams(step_s=args.step_s, ambient_c=args.ambient,
                            face_min_c=args.face_min, face_max_c=args.face_max,
                            threshold_c=args.threshold,
                            window_s=args.window_h * 3600.0 if args.window_h > 0 else math.inf,
                            overlap_s=args.overlap_h * 3600.0 if args.window_h > 0 else 0.0,
                            start=args.start, polarity=args.polarity, lead_s=args.lead_s)
    except ConfigError as exc:       # name the option, not the field it fills
        text = str(exc)
        for field, option in _OPTIONS.items():
            text = text.replace(f'PlanParams.{field} =', f'{option}: PlanParams.{field} =')
        raise ConfigError(text) from None
    plan = plan_profile(profile, models, params, args.interpolation)
    if args.png:
        _png(plan, args.png)
    if args.json is not None:
        write_json(plan.to_dict(trajectories=not args.no_trajectories), args.json)
        if args.json == '-':
            return 0
    print(f'{args.profile}: bound MAE {plan.bound_mae_c:.4f} °C, max {plan.bound_max_c:.3f} °C '
          f'({profile.duration_s / 3600:.2f} h on a {args.step_s:g}-s grid, {plan.windows} '
          f'window(s), {plan.solve_s:.1f} s'
          + (f', the start announced {params.lead_planned_s:g} s ahead'
             if params.lead_steps else '') + ')')
    if plan.infeasible:
        print(f'  {len(plan.infeasible)} segment(s) where |error| > {args.threshold} °C even at '
              'the optimum:')
        for s in plan.infeasible:
            print(f'    {s.start_s / 3600:7.2f} h - {s.end_s / 3600:7.2f} h  worst '
                  f'{s.worst_error_c:+.2f} °C: {s.shortfall}')
    else:
        print(f'  feasible: |error| <= {args.threshold} °C everywhere')
    if args.png:
        print(f'  plot: {args.png}')
    return 0
