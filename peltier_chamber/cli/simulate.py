"""``peltier-chamber simulate``: the trial in the offline engine."""
from __future__ import annotations

import sys
from pathlib import Path

from .common import METRIC_LABELS, default_profile, write_json

NAME = 'simulate'
HELP = ('the trial in the offline engine')


def add_arguments(p) -> None:
    from ..core.trial_spec import add_trial_arguments
    add_trial_arguments(p)
    p.add_argument('--batch', type=int, default=1, help='N > 1: seeds seed..seed+N-1 as one '
                   'vectorised batch (with --profiles / --ambients: every combination)')
    p.add_argument('--profiles', nargs='+', help='several profiles, one batch')
    p.add_argument('--ambients', help='several ambients, °C, comma-separated, one batch')
    p.add_argument('--json', action='store_true', help='print the metrics as JSON')
    p.add_argument('--metrics-json', help='also write the metrics JSON to this file')


def run(args) -> int:
    from ..core.engine import simulate
    from ..core.trial_spec import spec_from_args
    if args.batch > 1 or args.profiles or args.ambients:
        return _simulate_batch(args)
    spec = spec_from_args(args)
    cfg = spec.engine_config()
    profile = cfg.profile
    for warning in (spec.duration_warning(profile), spec.authority_warning(profile)):
        if warning:
            print(f'simulate: warning: {warning}', file=sys.stderr, flush=True)
    result = simulate(cfg, progress=not args.json and sys.stderr.isatty())
    # the measured air (as a bag records it), and the plant's true air (simulation only), both
    # over the profile part (after pre-conditioning)
    if args.json:
        write_json(result.metrics, '-')
    else:
        pre = (f' ({result.profile_start_s / 3600:.2f} h pre-conditioning, not in the '
               'metrics)' if result.profile_start_s > 0 else '')
        print(f'simulate: profile {profile.source} ({profile.duration_s / 3600:.1f} h), trial '
              f'{result.t_s[-1] / 3600:.1f} h{pre}, controller {args.controller}, plant '
              f'{args.plant}, ambient {args.ambient} °C, seed {args.seed}')
        print(f'  {result.t_s.size} samples in {result.wall_s:.2f} s '
              f'({result.steps_per_s:,.0f} steps/s, {result.t_s[-1] / result.wall_s:,.0f}x real time)')
        for key, label, unit in METRIC_LABELS:
            print(f'  {label:6s} {result.metrics[key]:10.4f} {unit}   (true air '
                  f'{result.metrics["true_air"][key]:.4f})')
    if args.metrics_json:
        write_json(result.metrics, args.metrics_json)
    return 0


def _simulate_batch(args) -> int:
    """Scenarios = profiles x ambients x seeds, as one vectorised batch."""
    import itertools
    import numpy as np
    from dataclasses import replace
    from ..core.engine import simulate_batch
    from ..core.trial_spec import spec_from_args
    from ..core.errors import ConfigError
    from ..core.profiles import load_profile
    profiles = [load_profile(p) for p in (args.profiles or [args.profile or default_profile()])]
    try:
        ambients = ([float(a) for a in args.ambients.split(',')] if args.ambients
                    else [args.ambient])
    except ValueError:
        raise ConfigError(f'--ambients {args.ambients!r}: a comma-separated list of °C') from None
    if args.batch < 1:
        raise ConfigError(f'--batch {args.batch}: the number of seeds must be >= 1')
    seeds = range(args.seed, args.seed + args.batch)
    combos = list(itertools.product(profiles, ambients, seeds))
    base = spec_from_args(args).engine_config()
    # a batch shares one clock and one playback: no per-scenario preview, no pre-conditioning
    # (the scenarios would start their profiles at different samples)
    for name, asked, what in (
            ('preview', args.preview, "runs the paper's pure cascade (the preview follows "
             "each scenario's own playback"),
            ('precondition', args.precondition, 'starts every scenario from rest '
             '(pre-conditioning would start their profiles at different samples')):
        if getattr(base, name):
            # said whether asked for or a default: a batch's figures are not the single
            # trial's (the default preview and pre-conditioning are off in it)
            print(f'simulate: a batch {what}: simulate them one by one for it)',
                  file=sys.stderr)
            base = replace(base, **{name: False})
    cfgs = [replace(base, profile=p, ambient_c=a, seed=sd) for p, a, sd in combos]
    result = simulate_batch(cfgs, progress=not args.json and sys.stderr.isatty())
    rows = [{'profile': p.source, 'ambient_c': a, 'seed': sd, 'metrics': m}
            for (p, a, sd), m in zip(combos, result.metrics)]
    if args.json:
        write_json(rows, '-')
    else:
        print(f'simulate: {len(cfgs)} scenarios ({len(profiles)} profile(s) x {len(ambients)} '
              f'ambient(s) x {len(seeds)} seed(s)), controller {args.controller}, plant '
              f'{args.plant}: {result.duty.shape[0]} samples each in {result.wall_s:.2f} s '
              f'({result.scenario_steps_per_s:,.0f} scenario-steps/s)')
        if len(rows) <= 20:
            for r in rows:
                print(f'  {Path(r["profile"]).name:24s} {r["ambient_c"]:6.1f} °C seed '
                      f'{r["seed"]:4d}  MAE {r["metrics"]["mae"]:.4f}  RMSE '
                      f'{r["metrics"]["rmse"]:.4f}  R2 {r["metrics"]["r2"]:.4f}')
        for key, label, unit in METRIC_LABELS:
            v = np.array([r['metrics'][key] for r in rows])
            print(f'  {label:6s} mean {v.mean():10.4f}  min {v.min():10.4f}  max {v.max():10.4f}'
                  f' {unit}')
    if args.metrics_json:
        write_json(rows, args.metrics_json)
    return 0
