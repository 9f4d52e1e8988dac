"""The plan (LP bound on a trace) and the preview feedforward: figures, not a test.

Prints the planning time of the bundled 24-h and 36-day traces, the bound (MAE, max, infeasible
segments) of the bundled and seeded traces, how the windowing and the formulation's choices
change the bound on the 24-h trace, and with ``--preview`` the 24-h MAE of the cascade without
preview, with preview from the reference (model inverse) and with preview from the plan's air,
on the fopdt and the physical plant (sensors with noise, seed 0; about 1 min per plant).

Usage: python bench/bench_plan.py [--preview] [--seeds 4,7,11]
Wall and CPU time are both printed: on a shared machine the CPU time is the figure to compare
against the 60-s target (the wall time includes what the other processes take).
"""
import argparse
import math
import sys
import time

import numpy as np

from peltier_chamber.core.config import cascade_params, config_dir, load_models
from peltier_chamber.core.planning import PlanParams, plan_profile
from peltier_chamber.core.profiles import generate_cold_chain, load_profile, parse_profile


def seeded(hours, seed):
    t, v, _ = generate_cold_chain(hours, seed=seed)
    return parse_profile('time_s,temperature_c\n' + '\n'.join(f'{a:.0f},{b:.1f}'
                                                               for a, b in zip(t, v)),
                         f'profile --duration-h {hours:g} --seed {seed}')


def show(name, plan, wall, cpu):
    print(f'  {name:42s} bound MAE {plan.bound_mae_c:.6f}  max {plan.bound_max_c:6.3f} degC  '
          f'{len(plan.infeasible):3d} infeasible  {plan.windows:3d} window(s)  {wall:6.2f} s '
          f'wall, {cpu:6.2f} s CPU', flush=True)


def timed(profile, params=PlanParams(), interpolation='linear'):
    t0, c0 = time.perf_counter(), time.process_time()
    plan = plan_profile(profile, load_models(), params, interpolation)
    return plan, time.perf_counter() - t0, time.process_time() - c0


def bounds(seeds):
    base = config_dir() / 'profiles'
    day = load_profile(base / 'cold_chain_24h.csv')
    print('Bound and planning time (60-s grid, 20 degC ambient, settled at the first reference, '
          'shared H-bridge, 6-h windows with 1-h overlap):')
    for name, prof in (('cold_chain_24h.csv', day),
                       ('cold_chain_36d.csv', load_profile(base / 'cold_chain_36d.csv'))):
        show(name, *timed(prof))
    for s in seeds:
        show(f'seeded 72 h, seed {s}', *timed(seeded(72, s)))
    print('\nThe 24-h trace, one choice changed at a time:')
    for label, params, interp in (
            ('whole trace, one LP', PlanParams(window_s=math.inf), 'linear'),
            ('12-h windows, 2-h overlap', PlanParams(window_s=12 * 3600.0, overlap_s=7200.0),
             'linear'),
            ('6-h windows, 1-h overlap (default)', PlanParams(), 'linear'),
            ('2-h windows, 30-min overlap', PlanParams(window_s=7200.0, overlap_s=1800.0),
             'linear'),
            ('1-h windows, 10-min overlap', PlanParams(window_s=3600.0, overlap_s=600.0),
             'linear'),
            ('start from rest (engine start)', PlanParams(start='rest'), 'linear'),
            ('zero-order hold of the logger samples', PlanParams(), 'hold'),
            ('one polarity per step (exclusive)', PlanParams(polarity='exclusive'), 'linear'),
            ('30-s grid, whole trace', PlanParams(step_s=30.0, window_s=math.inf), 'linear')):
        show(label, *timed(day, params, interp))


def run_cascade(ref, plant, target=None, preview=True):
    """AirLoop (through PreviewAirLoop) + FaceLoop + ChamberSim by hand, 1-s samples."""
    from peltier_chamber.core.chamber_sim import ChamberSim
    from peltier_chamber.core.control import AirLoop, FaceLoop
    from peltier_chamber.core.control.preview import (PreviewAirLoop, PreviewFeedforward,
                                                      PreviewParams)
    params = cascade_params()
    sim = ChamberSim(plant, dt_s=1.0, ambient_c=20.0, seed=0, initial_air_c=float(ref[0]))
    face = FaceLoop(params.face)
    face.set_neutral(20.0)
    pv = PreviewFeedforward(PreviewParams.from_cascade(params)) if preview else None
    outer = PreviewAirLoop(AirLoop(params.air), pv)
    h = PreviewParams.from_cascade(params).horizon_samples + 1
    tg = ref if target is None else target
    pad = np.concatenate((tg, np.full(h, tg[-1])))
    air, meas, duty = (np.empty(ref.size) for _ in range(3))
    t0 = time.perf_counter()
    for k in range(ref.size):
        s = sim.sample()
        f = outer.step(float(k), pad[k:k + h], s.air_c, face_c=s.face_c,
                       inner_saturated=face.saturated)
        d = face.step(float(k), f, s.face_c)
        air[k], meas[k], duty[k] = s.air_true_c, s.air_c, d
        sim.apply(d)
    return air, meas, duty, (time.perf_counter() - t0) / ref.size


def preview_figures():
    day = load_profile(config_dir() / 'profiles' / 'cold_chain_24h.csv')
    t = np.arange(int(day.duration_s) + 1.0)
    ref = day.at(t)
    plan = plan_profile(day, load_models(), PlanParams())
    plan_x = plan_profile(day, load_models(), PlanParams(polarity='exclusive'))
    print(f'\nPreview on cold_chain_24h (bound {plan.bound_mae_c:.4f} degC; MAE of the true / '
          'measured air; sigma of the duty change):')
    for plant in ('fopdt', 'physical'):
        for label, kw in (('no preview (Table 8 cascade)', dict(preview=False)),
                          ('preview: model inverse of the reference', {}),
                          ('preview: the plan\'s air (exclusive)', dict(target=plan_x.air_at(t)))):
            air, meas, duty, per = run_cascade(ref, plant, **kw)
            print(f'  {plant:8s} {label:42s} MAE {np.abs(air - ref).mean():.4f} / '
                  f'{np.abs(meas - ref).mean():.4f} degC  max {np.abs(air - ref).max():5.2f}  '
                  f'sd(dduty) {np.diff(duty).std():.4f}  {per * 1e6:5.1f} us/sample',
                  flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--preview', action='store_true')
    ap.add_argument('--seeds', default='4,7,11')
    args = ap.parse_args(argv)
    bounds([int(s) for s in args.seeds.split(',') if s])
    if args.preview:
        preview_figures()
    return 0


if __name__ == '__main__':
    sys.exit(main())
