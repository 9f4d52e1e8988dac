"""``peltier-chamber`` command line (DESIGN.md "CLI"; also ``python -m peltier_chamber``).

Subcommands available so far: ``simulate``, ``tune``, ``compare``, ``step-test`` (simulated
plant), ``identify``, ``check-profile`` and ``profile`` (the generator of the bundled traces).
``run`` and ``report`` come with the node graph and recording.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .core.errors import PeltierChamberError

METRIC_LABELS = (('mae', 'MAE', 'degC'), ('medae', 'MedAE', 'degC'), ('mse', 'MSE', 'degC^2'),
                 ('rmse', 'RMSE', 'degC'), ('bias', 'Bias', 'degC'), ('sd', 'SD', 'degC'),
                 ('r2', 'R^2', ''))


def default_profile() -> Path:
    from .core.config import config_dir
    return config_dir() / 'profiles' / 'cold_chain_24h.csv'


def _write_json(obj, target) -> None:
    text = json.dumps(obj, indent=2, sort_keys=False)
    if target in (None, '-'):
        print(text)
    else:
        Path(target).write_text(text + '\n')


def cmd_simulate(args) -> int:
    from .core.engine import TrialConfig, simulate
    from .core.profiles import load_profile
    if args.batch > 1 or args.profiles or args.ambients:
        return _simulate_batch(args)
    profile = load_profile(args.profile or default_profile())
    cfg = TrialConfig(profile, controller_set=args.controller, plant=args.plant,
                      ambient_c=args.ambient, seed=args.seed, interpolation=args.interpolation,
                      duration_s=args.duration_h * 3600.0 if args.duration_h else None,
                      plant_overrides={'load_mass_kg': args.load_kg} if args.load_kg else {})
    result = simulate(cfg, progress=not args.json and sys.stderr.isatty())
    if args.json:
        _write_json(result.metrics, '-')
    else:
        print(f'simulate: profile {profile.source} ({result.t_s[-1] / 3600:.1f} h), controller '
              f'{args.controller}, plant {args.plant}, ambient {args.ambient} degC, seed {args.seed}')
        print(f'  {result.t_s.size} samples in {result.wall_s:.2f} s '
              f'({result.steps_per_s:,.0f} steps/s, {result.t_s[-1] / result.wall_s:,.0f}x real time)')
        for key, label, unit in METRIC_LABELS:
            print(f'  {label:6s} {result.metrics[key]:10.4f} {unit}')
    if args.metrics_json:
        _write_json(result.metrics, args.metrics_json)
    return 0


def _simulate_batch(args) -> int:
    """Scenarios = profiles x ambients x seeds, as one vectorised batch."""
    import itertools
    import numpy as np
    from .core.engine import TrialConfig, simulate_batch
    from .core.errors import ConfigError
    from .core.profiles import load_profile
    profiles = [load_profile(p) for p in (args.profiles or [args.profile or default_profile()])]
    try:
        ambients = ([float(a) for a in args.ambients.split(',')] if args.ambients
                    else [args.ambient])
    except ValueError:
        raise ConfigError(f'--ambients {args.ambients!r}: a comma-separated list of degC') from None
    if args.batch < 1:
        raise ConfigError(f'--batch {args.batch}: the number of seeds must be >= 1')
    seeds = range(args.seed, args.seed + args.batch)
    combos = list(itertools.product(profiles, ambients, seeds))
    cfgs = [TrialConfig(p, controller_set=args.controller, plant=args.plant, ambient_c=a,
                        seed=sd, interpolation=args.interpolation,
                        duration_s=args.duration_h * 3600.0 if args.duration_h else None,
                        plant_overrides={'load_mass_kg': args.load_kg} if args.load_kg else {})
            for p, a, sd in combos]
    result = simulate_batch(cfgs, progress=not args.json and sys.stderr.isatty())
    rows = [{'profile': p.source, 'ambient_c': a, 'seed': sd, 'metrics': m}
            for (p, a, sd), m in zip(combos, result.metrics)]
    if args.json:
        _write_json(rows, '-')
    else:
        print(f'simulate: {len(cfgs)} scenarios ({len(profiles)} profile(s) x {len(ambients)} '
              f'ambient(s) x {len(seeds)} seed(s)), controller {args.controller}, plant '
              f'{args.plant}: {result.duty.shape[0]} samples each in {result.wall_s:.2f} s '
              f'({result.scenario_steps_per_s:,.0f} scenario-steps/s)')
        if len(rows) <= 20:
            for r in rows:
                print(f'  {Path(r["profile"]).name:24s} {r["ambient_c"]:6.1f} degC seed '
                      f'{r["seed"]:4d}  MAE {r["metrics"]["mae"]:.4f}  RMSE '
                      f'{r["metrics"]["rmse"]:.4f}  R2 {r["metrics"]["r2"]:.4f}')
        for key, label, unit in METRIC_LABELS:
            v = np.array([r['metrics'][key] for r in rows])
            print(f'  {label:6s} mean {v.mean():10.4f}  min {v.min():10.4f}  max {v.max():10.4f}'
                  f' {unit}')
    if args.metrics_json:
        _write_json(rows, args.metrics_json)
    return 0


def _bag_dirs(args, specs) -> list:
    if args.no_bag:
        return []
    import time as _time
    from .nodes.bringup import bag_dirs
    return bag_dirs(args.bag or Path('out') / 'bags' / _time.strftime('trial-%Y%m%d-%H%M%S'),
                    specs)


def _write_trial_json(bag: Path, spec, args) -> None:
    from dataclasses import replace
    from .nodes.bringup import write_trial_json
    write_trial_json(bag, replace(spec, storage=args.storage),
                     'peltier-chamber ' + ' '.join(sys.argv[1:]), processes=bool(args.processes))


def cmd_run(args) -> int:
    from .nodes.bringup import specs_from_args
    from .nodes.trial import run_graph
    from .recording.bag import check_writable
    specs = specs_from_args(args)
    if args.plant == 'hardware':
        print('run: error: a hardware trial runs in real time; start it with chamber_bringup '
              '--plant hardware --port DEV and record it with the recorder node (run drives '
              'simulated trials to their end)', file=sys.stderr)
        return 2
    bags = _bag_dirs(args, specs)
    for bag, spec in zip(bags, specs):
        check_writable(bag)            # refused before anything starts
        _write_trial_json(bag, spec, args)
    try:
        trials = run_graph(specs, processes=args.processes, bags=bags, storage=args.storage,
                           flush_interval_s=args.flush_interval_s,
                           progress=not args.json and sys.stderr.isatty())
    except KeyboardInterrupt:
        print('run: interrupted, every node stopped', file=sys.stderr)
        return 130
    for tr in trials:
        if args.json:
            continue
        s = tr.spec
        print(f'run: {s.namespace}: profile {s.profile} ({s.duration_s / 3600:.1f} h), controller '
              f'{s.controller_set}, plant {s.plant}, ambient {s.ambient_c} degC, seed {s.seed}'
              f'{", one process per node" if args.processes else ""}')
        print(f'  {tr.samples} samples in {tr.wall_s:.2f} s ({tr.steps_per_s:,.0f} steps/s, '
              f'{s.duration_s / tr.wall_s:,.0f}x real time)')
        for key, label, unit in METRIC_LABELS:
            print(f'  {label:6s} {tr.metrics[key]:10.4f} {unit}')
    for bag in bags:
        print(f'  bag: {bag}', file=sys.stderr if args.json else sys.stdout)
    metrics = trials[0].metrics if len(trials) == 1 else {
        tr.spec.namespace: tr.metrics for tr in trials}
    if args.json:
        _write_json(metrics, '-')
    if args.metrics_json:
        _write_json(metrics, args.metrics_json)
    return 0


def cmd_report(args) -> int:
    from .report import write_report
    m = write_report(args.bag, args.out)
    print(f'report: {args.out}/index.html ({m["samples"]} samples, {m["duration_h"]:.2f} h): '
          f'MAE {m["mae"]:.4f} degC, RMSE {m["rmse"]:.4f} degC, R^2 {m["r2"]:.4f}')
    return 0


def cmd_peltier_curves(args) -> int:
    """The data and plot of the paper's Figure 2 for the TEC1-12708 (eqs 1-11)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    import numpy as np
    from .core.plant.peltier import TEC1_12708, TecModule, figure2_curves
    m = TecModule.from_datasheet(**TEC1_12708)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    c = figure2_curves(m, t_hot_k=args.t_hot_k)
    i, d = c['current_a'], c['delta_t_k']
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    for j, dt in enumerate(d):
        axes[0].plot(i, c['q_c_w'][j], label=f'ΔT {dt:.0f} K')
        axes[1].plot(i, c['q_h_w'][j], label=f'ΔT {dt:.0f} K')
        axes[2].plot(i, np.where(c['cop_c'][j] > 0, c['cop_c'][j], np.nan), label=f'ΔT {dt:.0f} K')
    for ax, what in zip(axes, ('Q_c, heat absorbed (W)', 'Q_h, heat released (W)', 'COP_c')):
        ax.set(xlabel='current (A)', ylabel=what)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f'TEC1-12708 (R {m.r_ohm:.3f} Ω, K {m.k_w_per_k:.3f} W/K, S {m.s_v_per_k:.4f} '
                 f'V/K), hot side {args.t_hot_k:.0f} K: eqs (2)-(5)')
    fig.tight_layout()
    fig.savefig(out / 'figure2.png', dpi=110)
    plt.close(fig)
    rows = [(dt, a, qc, qh, cop) for j, dt in enumerate(d)
            for a, qc, qh, cop in zip(i, c['q_c_w'][j], c['q_h_w'][j], c['cop_c'][j])]
    np.savetxt(out / 'figure2.csv', np.array(rows), delimiter=',', comments='', fmt='%.6g',
               header='delta_t_k,current_a,q_c_w,q_h_w,cop_c')
    print(f'peltier-curves: {out}/figure2.png, {out}/figure2.csv')
    return 0


def cmd_tune(args) -> int:
    from .core.config import load_models
    from .core.tuning.rules import METHODS, tune_all
    table = tune_all(load_models(args.models))
    if args.json:
        _write_json({loop: {m: t.as_json() for m, t in methods.items()}
                     for loop, methods in table.items()}, '-')
        return 0
    print('Table 6: initial settings from config/models.yaml (times in minutes)')
    print(f'{"loop":5s} {"method":6s} ' + ' '.join(f'{k:>8s}' for k in
          ('kp', 'ti', 'td', 'lambda', 'mu', 'eta', 'kb', 'nu')))
    for loop, methods in table.items():
        for m in METHODS:
            vals = methods[m].as_json().values()
            print(f'{loop:5s} {m:6s} ' + ' '.join(f'{v:8.3f}' for v in vals))
    return 0


def cmd_compare(args) -> int:
    from .core.config import cascade_params, load_models
    from .core.tuning.compare import PAPER_TABLE7, indices_for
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
        _write_json({k: {'ours': v, 'paper': PAPER_TABLE7[k]} for k, v in out.items()}, '-')
        return 0
    print('Table 7: +40 degC and -10 degC air steps, 2 h each, summed (time in min; TV on the '
          'duty in %, and TVf on the face reference in degC)')
    print(f'{"set":6s}' + ''.join(f'{k:>22s}' for k in ('ISE ours/paper', 'IAE ours/paper',
                                                       'ITAE ours/paper', 'TV ours/paper'))
          + f'{"TVf ours":>10s}')
    for key, v in out.items():
        p = PAPER_TABLE7[key]
        print(f'{key:6s}' + ''.join(f'{v[k]:11.1f}/{p[k]:10.1f}' for k in ('ise', 'iae', 'itae', 'tv'))
              + f'{v["tv_face_ref"]:10.1f}')
    return 0


def cmd_check_profile(args) -> int:
    from .core.profiles import ProfileLimits, load_profile
    limits = ProfileLimits(min_c=args.min_c, max_c=args.max_c, max_gap_s=args.max_gap_s)
    p = load_profile(args.csv, limits)
    print(f'{args.csv}: OK, {p.t_s.size} samples over {p.duration_s / 3600:.2f} h, '
          f'{p.temperature_c.min():.2f} .. {p.temperature_c.max():.2f} degC')
    # authority on the identified model (SPEC.md 3): lowest holdable air at this ambient
    from .core.config import load_models
    m = load_models()
    lowest = args.ambient - m['G_T'].gain * m['G_Dc'].gain
    if p.temperature_c.min() < lowest + 0.5:
        print(f'  warning: holds below {lowest + 0.5:.1f} degC are at or past the cooling authority '
              f'of the identified chamber at {args.ambient} degC ambient (lowest ~{lowest:.1f} degC)')
    return 0


def cmd_profile(args) -> int:
    from .core.profiles import generate_cold_chain, write_profile
    t, v, header = generate_cold_chain(args.duration_h, seed=args.seed,
                                       interval_min=args.interval_min, hold_c=args.hold_c,
                                       ambient_c=args.ambient)
    write_profile(args.out, t, v, header)
    print(f'profile: wrote {args.out} ({t.size} samples, {args.duration_h} h)')
    return 0


def cmd_step_test(args) -> int:
    import numpy as np
    from .core.errors import ConfigError
    from .core.tuning.identification import step_test_on_plant
    a, b = (-1.0, 1.0) if args.direction == 'heating' else (1.0, -1.0)
    a, b = a * args.amplitude, b * args.amplitude
    a = a if args.duty_from is None else args.duty_from
    b = b if args.duty_to is None else args.duty_to
    for name, v in (('--duty-from', a), ('--duty-to', b)):
        if not -1.0 <= v <= 1.0:
            raise ConfigError(f'{name} {v}: a duty is in [-1, 1]')
    if args.plant == 'hardware':
        if not args.port:
            raise ConfigError('--plant hardware needs --port DEV (the ESP32\'s serial device)')
        from .link.device_plant import DevicePlant
        plant = DevicePlant(args.port, watchdog_ms=args.watchdog_ms,
                            heartbeat_s=args.heartbeat_s)
        sensors = {}
        what = f'the chamber on {args.port}'
    else:
        from .core.engine import make_plant
        from .core.plant.sensors import AIR_SHTC3, FACE_NTC, SensorParams, make_sensor
        plant = make_plant(args.plant, 1.0, args.ambient)
        # ntc: the chamber's NTC through its divider and ADC (window about -20...70 degC);
        # generic: 0.25 degC noise, 0.05 degC steps, no window (a thermocouple logger, say)
        face_params = FACE_NTC if args.face_sensor == 'ntc' else SensorParams(0.25, 0.05)
        sensors = {'air_sensor': make_sensor(AIR_SHTC3, 2 * args.seed + 1),
                   'face_sensor': make_sensor(face_params, 2 * args.seed + 2)}
        what = f'the simulated {args.plant} plant'
    header = (f'# step test on {what}: duty {a:+.2f} -> {b:+.2f} after {args.settle_h} h '
              f'settling, ambient {args.ambient} degC, seed {args.seed}\ntime_s,duty,face_c,air_c\n')
    # rows are written as they are taken: an interrupted test keeps what it recorded
    with open(args.out, 'w') as out:
        out.write(header)

        def row(t, d, f, air):
            out.write(f'{t:.1f},{d:.4f},{f:.4f},{air:.4f}\n')
            if args.plant == 'hardware':
                out.flush()
        try:
            t, d, f, air = step_test_on_plant(plant, duty_from=a, duty_to=b,
                                              settle_s=args.settle_h * 3600,
                                              record_s=args.record_h * 3600, on_sample=row,
                                              **sensors)
        finally:
            if args.plant == 'hardware':
                plant.close()
    print(f'step-test: wrote {args.out} ({t.size} samples)')
    if args.plant != 'hardware' and args.face_sensor == 'ntc':
        from .core.plant.sensors import FACE_NTC
        lo, hi = FACE_NTC.temperature(FACE_NTC.v_min_v), FACE_NTC.temperature(FACE_NTC.v_max_v)
        clipped = int(np.sum((f <= lo + 0.05) | (f >= hi - 0.05)))
        if clipped:
            print(f'step-test: warning: {clipped} face readings at the NTC/ADC window '
                  f'({lo:.1f} / {hi:.1f} degC): the duty -> face fit will be wrong; use a '
                  'smaller --amplitude or --face-sensor generic', file=sys.stderr)
    if args.bag:
        from .recording.step_test_bag import write_step_test_bag
        write_step_test_bag(args.bag, t, d, f, air)
        print(f'step-test: wrote the bag {args.bag}')
    return 0


def cmd_identify(args) -> int:
    import numpy as np
    from .core.errors import DataError
    from .core.tuning.identification import identify_step_test
    path = Path(args.data)
    if path.is_dir():                      # a bag of a step test (or of any trial)
        from .recording.step_test_bag import read_step_test_bag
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
                # the paper's Omega: degC of face per unit duty from the D = 0 (ambient) state
                tail = col['face_c'][-max(len(data) // 10, 3):].mean()
                row['omega_from_d0'] = (tail - args.ambient) / col['duty'][-1]
            out.setdefault(model, {})[method] = row
    if args.json:
        _write_json(out, '-')
        return 0
    for model, by_method in out.items():
        for method, row in by_method.items():
            extra = f", Omega from D=0 {row['omega_from_d0']:.2f}" if 'omega_from_d0' in row else ''
            print(f"{model} {method:13s} gain {row['gain']:9.4f}  tau {row['tau_min']:7.2f} min  "
                  f"L {row['dead_time_min']:5.2f} min  rmse {row['rmse']:.3f}{extra}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='peltier-chamber', description=__doc__.split('\n')[0])
    sub = ap.add_subparsers(dest='command', required=True)

    s = sub.add_parser('simulate', help='the trial in the offline engine')
    s.add_argument('--profile', help='profile CSV (default: bundled 24-h cold-chain trace)')
    s.add_argument('--controller', default='optimized', help='parameter set of '
                   'config/controllers.yaml: optimized (Table 8), baseline-zn, baseline-simc, ...')
    s.add_argument('--plant', default='physical', choices=['physical', 'fopdt'],
                   help='physical: the nonlinear plant of eqs 12-16 (config/plant.yaml, default); '
                   'fopdt: the identified switched FOPDT plant of Table 5')
    s.add_argument('--ambient', type=float, default=20.0, help='ambient temperature, degC')
    s.add_argument('--load-kg', type=float, default=0.0, help='product load in the chamber, kg '
                   '(physical plant; the paper validated with ~4 kg of cherry tomatoes)')
    s.add_argument('--seed', type=int, default=0)
    s.add_argument('--interpolation', default='linear', choices=['linear', 'hold'])
    s.add_argument('--duration-h', type=float, help='stop after this many hours')
    s.add_argument('--batch', type=int, default=1, help='N > 1: seeds seed..seed+N-1 as one '
                   'vectorised batch (with --profiles / --ambients: every combination)')
    s.add_argument('--profiles', nargs='+', help='several profiles, one batch')
    s.add_argument('--ambients', help='several ambients, degC, comma-separated, one batch')
    s.add_argument('--json', action='store_true', help='print the metrics as JSON')
    s.add_argument('--metrics-json', help='also write the metrics JSON to this file')
    s.set_defaults(func=cmd_simulate)

    r = sub.add_parser('run', help='the main job: the ROS graph plays a profile to its end')
    from .nodes.bringup import add_chamber_arguments
    add_chamber_arguments(r, log_level='warn')
    r.add_argument('--bag', help='bag directory (default out/bags/trial-<date>-<time>)')
    r.add_argument('--storage', default='mcap', choices=['mcap', 'sqlite3'])
    r.add_argument('--no-bag', action='store_true', help='do not record')
    r.add_argument('--flush-interval-s', type=float, default=60.0,
                   help='wall time between bag parts: the most a hard kill can lose')
    r.add_argument('--json', action='store_true', help='print the metrics as JSON')
    r.add_argument('--metrics-json', help='also write the metrics JSON to this file')
    r.set_defaults(func=cmd_run)

    pc = sub.add_parser('peltier-curves', help='Figure 2: TEC1-12708 heat flows and COP')
    pc.add_argument('--out', required=True)
    pc.add_argument('--t-hot-k', type=float, default=298.0)
    pc.set_defaults(func=cmd_peltier_curves)

    rp = sub.add_parser('report', help='metrics and figures of a trial bag')
    rp.add_argument('bag')
    rp.add_argument('--out', required=True, help='output directory')
    rp.set_defaults(func=cmd_report)

    t = sub.add_parser('tune', help='Table 6 from config/models.yaml')
    t.add_argument('--models', help='models YAML (default config/models.yaml)')
    t.add_argument('--json', action='store_true')
    t.set_defaults(func=cmd_tune)

    c = sub.add_parser('compare', help='Table 7: every tuning on the paper\'s step tests')
    c.add_argument('--models', help='models YAML (default config/models.yaml)')
    c.add_argument('--plant', default='fopdt', choices=['fopdt', 'physical'],
                   help='fopdt (default): the identified plant the paper compared on; physical: eqs 12-16')
    c.add_argument('--air-filter-s', type=float,
                   help='air measurement filter, s (default: the controller\'s, '
                   'config/controllers.yaml)')
    c.add_argument('--smith', action='store_true',
                   help='with the Smith predictors (default: without, as Table 7 was computed)')
    c.add_argument('--json', action='store_true')
    c.set_defaults(func=cmd_compare)

    k = sub.add_parser('check-profile', help='validate a profile CSV')
    k.add_argument('csv')
    k.add_argument('--min-c', type=float, default=-10.0)
    k.add_argument('--max-c', type=float, default=60.0)
    k.add_argument('--max-gap-s', type=float, default=6 * 3600.0)
    k.add_argument('--ambient', type=float, default=20.0)
    k.set_defaults(func=cmd_check_profile)

    st = sub.add_parser('step-test', help='the identification experiment (simulated plant or '
                        'the chamber\'s ESP32)')
    st.add_argument('--out', required=True, help='CSV to write (time_s,duty,face_c,air_c)')
    st.add_argument('--direction', choices=['heating', 'cooling'], default='heating',
                    help='heating: duty -A -> +A; cooling: +A -> -A (the paper: A = 100 %%)')
    st.add_argument('--amplitude', type=float, default=1.0)
    st.add_argument('--plant', default='physical', choices=['physical', 'fopdt', 'hardware'],
                    help='hardware: the chamber on --port, through the serial link')
    st.add_argument('--port', default='', help='serial device of the ESP32 (--plant hardware)')
    st.add_argument('--watchdog-ms', type=int, default=500,
                    help='device watchdog (--plant hardware), ms of device time')
    st.add_argument('--heartbeat-s', type=float, default=0.1,
                    help='command repetition (--plant hardware), s of wall time')
    st.add_argument('--duty-from', type=float, help='duty before the step (overrides '
                    '--direction/--amplitude)')
    st.add_argument('--duty-to', type=float, help='duty after the step')
    st.add_argument('--face-sensor', choices=['ntc', 'generic'], default='ntc',
                    help='ntc: the chamber\'s NTC + ADC model; generic: 0.25 degC noise, no window')
    st.add_argument('--bag', help='also write the step test as a rosbag2 bag (identify reads it)')
    st.add_argument('--settle-h', type=float, default=6.0)
    st.add_argument('--record-h', type=float, default=3.0)
    st.add_argument('--ambient', type=float, default=20.0)
    st.add_argument('--seed', type=int, default=0)
    st.set_defaults(func=cmd_step_test)

    i = sub.add_parser('identify', help='FOPDT models from a step-test CSV or bag')
    i.add_argument('data')
    i.add_argument('--ambient', type=float, help='ambient degC: also report Omega from D = 0')
    i.add_argument('--json', action='store_true')
    i.set_defaults(func=cmd_identify)

    g = sub.add_parser('profile', help='generate a cold-chain trace (seeded)')
    g.add_argument('--out', required=True)
    g.add_argument('--duration-h', type=float, default=24.0)
    g.add_argument('--seed', type=int, default=0)
    g.add_argument('--interval-min', type=float, default=5.0)
    g.add_argument('--hold-c', type=float, default=4.0)
    g.add_argument('--ambient', type=float, default=20.0)
    g.set_defaults(func=cmd_profile)
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (PeltierChamberError, ConnectionError) as exc:   # ConnectionError: the serial link
        print(f'peltier-chamber {args.command}: error: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
