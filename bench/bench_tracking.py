"""Tracking a known trace against the plan's bound (issue 14's targets): figures, not a test.

For each trace (the bundled 24-h trace, the first ``--hours-36d`` hours of the bundled 36-day
trace, three 12-h chilled-room traces without warm events (``chilled_room_traces``; off with
``--no-chilled``), with ``--beyond`` eight more shapes (``beyond_traces``), and seeded traces
of ``generate_cold_chain``: compressor cycling, defrosts, door openings, a loading
excursion), on the fopdt and the physical plant at 20 degC ambient, Table 8
gains, sensors with noise (seed 0), pre-conditioned (the profile starts with the chamber settled
on its first reference, the start of the bound; ``--from-rest`` for the engine's default start),
figures over the profile part, through the offline engine (``simulate``, the same samples as the
graph):

* the plan's bound (``plan_profile``: LP on the Table 5 model, 6-h windows, shared bridge),
  settled with no warning of the start (the figure the issue's targets are stated against),
  and ``warned``: the bound when the start is announced ``PreconditionParams.lead_s`` ahead, as
  a pre-conditioned trial announces it (``PlanParams.lead_s``; the bound with ``--from-rest``);
* MAE of the true and of the measured air without preview (the paper's cascade), with the
  face-reference feedforward (``preview``) and with the duty feedforward of the face loop too
  (``preview+duty``, ``PreviewParams(duty_feedforward=True)``, the default);
* the ratio of the true-air MAE to the bound and to the warned bound, and the issue's target
  1.5 x bound + 0.02;
* sigma(delta duty) on holds: the samples whose reference stays within +-0.3 degC over the
  30 min either side (the issue's duty chatter);
* on the 24-h trace, the ZN baseline of Table 6 (``controller_set='baseline-zn'``, no
  preview) against ours: the ratio of the measured-air MAE.

``--sweep``: the physical plant with each main constant at -20 % and +20 % (as
``bench_robustness.py``, 4 kg load not added: the default plant), the 24-h trace (or
``--sweep-trace``), the three controllers (or ``--sweep-modes``): preview must not be worse
than the pure cascade by more than a small margin, and must not oscillate
(bench_robustness's detector on the flat windows).

Usage: python bench/bench_tracking.py [--seeds 4:24,7:24,11:48,13:72] [--hours-36d 72]
                                      [--plants fopdt,physical] [--sweep] [--no-traces]
                                      [--sweep-modes off,preview,preview+duty]
                                      [--sweep-trace cold_chain_24h]
About 20 s of CPU per simulated day and controller on an idle core.
"""
import argparse
import sys
import time
from dataclasses import dataclass, replace

import numpy as np
from scipy.ndimage import maximum_filter1d, minimum_filter1d

from peltier_chamber.core.config import cascade_params, config_dir, load_models
from peltier_chamber.core.control.preview import PreviewParams
from peltier_chamber.core.engine import TrialConfig, simulate
from peltier_chamber.core.planning import PlanParams, plan_profile
from peltier_chamber.core.playback import PreconditionParams
from peltier_chamber.core.profiles import Profile, generate_cold_chain, load_profile

sys.path.insert(0, str(__import__('pathlib').Path(__file__).resolve().parent))
from bench_robustness import CONSTANTS, oscillating_windows  # noqa: E402

PARAMS = cascade_params()
# trials start settled (pre-conditioning), as the plan's bound does (PlanParams start='settled');
# --from-rest: the engine's default start (air at the first reference, face at ambient, zero
# duty), whose start-up transient the bound does not contain
MODES = {'off': False,
         'preview': PreviewParams.from_cascade(PARAMS),
         'preview+duty': PreviewParams.default_trial(PARAMS)}
# for --sweep-modes only: the default without the measured amplitude
EXTRA_MODES = {'no-amplitude': replace(MODES['preview+duty'], amplitude_compensation=False),
               'lowered': replace(MODES['preview+duty'], recoverable_balanced=False)}


@dataclass
class Row:
    mae_true: float
    mae_meas: float
    chatter: float
    osc: str


def chilled_room_traces(hours=12.0):
    """Three 12-h traces of a chilled room, logged at 60 s and 0.1 degC, with no warm event:
    a 27-min compressor ripple of +-0.4 degC on a 6-h swing of +-0.3 degC around 4 degC; a
    compressor sawtooth (1 K, slow warm-up, 5-min pull-down); a slow random drift around
    5 degC (seed 0)."""
    t = np.arange(0.0, hours * 3600 + 1, 60.0)
    ph = (t % 1620.0) / 1620.0
    shapes = {
        'chilled ripple': 4 + 0.4 * np.sin(2 * np.pi * t / 1620) + 0.3 * np.sin(
            2 * np.pi * t / 21600),
        'chilled sawtooth': 3.5 + np.where(ph < 0.8, ph / 0.8, (1 - ph) / 0.2),
        'chilled drift': 5 + np.cumsum(np.random.default_rng(0).normal(0, 0.02, t.size))}
    return [(k, Profile(t, np.round(v, 1), k)) for k, v in shapes.items()]


def beyond_traces(hours=12.0):
    """Eight 12-h shapes outside the bench's cold chain (docs/tracking.md, "Traces beyond the
    bench"): a ripple in heating at 25 degC, a ripple across the 20 degC ambient, a diurnal
    swing 12-28 degC, a slow drift around 14 degC (seed 3), a 2 degC reefer with a +6-K
    defrost of 30 min every 6 h, a 3 degC dairy room (27-min ripple) with a +4-K door opening
    of 10 min every 4 h, 2-h steps between 2 and 30.9 degC (a parcel-lane test profile), and
    a freezer log shifted into the chilled band (a 27-min compressor sawtooth of +-1 K: 20 min
    warming, 7 min pulling down, on a 9-h swing of +-0.3 K around 4 degC, and a +18-K warm
    event at 6 h: 40 min up, 20 min there, back with the reefer's 40-min time constant)."""
    t = np.arange(0.0, hours * 3600 + 1, 60.0)
    rng = np.random.default_rng(3)
    ph = (t % 1620.0) / 1620.0
    since = t - 6 * 3600.0                      # the freezer log's warm event
    event = 18.0 * np.where(since < 0, 0, np.where(since < 2400, since / 2400, np.where(
        since < 3600, 1.0, np.exp(-(since - 3600) / 2400))))
    shapes = {
        'ripple at 25 C': 25 + 0.5 * np.sin(2 * np.pi * t / 1800) + 0.3 * np.sin(
            2 * np.pi * t / 21600),
        'ripple across ambient': 20 + 0.6 * np.sin(2 * np.pi * t / 1500),
        'diurnal 12-28 C': 20 + 8 * np.sin(2 * np.pi * t / 43200),
        'drift around 14 C': 14 + np.cumsum(rng.normal(0, 0.03, t.size)),
        'reefer with defrost': 2 + np.where((t % 21600) < 1800,
                                            6 * np.sin(np.pi * (t % 21600) / 1800), 0)
        + 0.3 * np.sin(2 * np.pi * t / 1200),
        'dairy room with doors': 3 + 0.4 * np.sin(2 * np.pi * t / 1620) + np.where(
            (t % 14400) < 600, 4 * np.sin(np.pi * (t % 14400) / 600), 0),
        # a parcel-lane test profile (ISTA 7E-like): 2-h levels between 2 and 30.9 degC, each
        # change a one-minute step
        'steps 2-31 C (ISTA-like)': np.array([10.0, 25.0, 18.0, 30.9, 22.0, 2.0])[
            np.minimum((t // 7200).astype(int), 5)],
        'freezer log, chilled band': 4 + np.where(ph < 0.75, -1 + 2 * ph / 0.75,
                                                  1 - 2 * (ph - 0.75) / 0.25)
        + 0.3 * np.sin(2 * np.pi * t / 32400) + event}
    return [(k, Profile(t, np.round(v, 1), k)) for k, v in shapes.items()]


def traces(seeds, hours_36d, chilled=True, beyond=False):
    base = config_dir() / 'profiles'
    out = [('cold_chain_24h', load_profile(base / 'cold_chain_24h.csv'))]
    if hours_36d > 0:
        full = load_profile(base / 'cold_chain_36d.csv')
        keep = full.t_s <= hours_36d * 3600
        out.append((f'cold_chain_36d[:{hours_36d:g}h]',
                    Profile(full.t_s[keep], full.temperature_c[keep], 'cold_chain_36d')))
    if chilled:
        out += chilled_room_traces()
    if beyond:
        out += beyond_traces()
    for seed, hours in seeds:
        t, v, _ = generate_cold_chain(hours, seed=seed)
        out.append((f'seed {seed}, {hours:g} h', Profile(np.asarray(t, float),
                                                          np.round(np.asarray(v, float), 1),
                                                          f'seed {seed}')))
    return out


def hold_chatter(ref, duty, half_window_s=1800, band_c=0.3):
    """sigma(delta duty) over the samples whose reference stays within +-band over +-window."""
    w = 2 * half_window_s + 1
    flat = (maximum_filter1d(ref, w) - minimum_filter1d(ref, w)) <= 2 * band_c
    dd = np.diff(duty)
    sel = flat[1:]
    return float(dd[sel].std()) if sel.sum() > 10 else float('nan')


def run(profile, plant, mode, *, controller_set='optimized', overrides=None,
        precondition=True):
    """One trial, pre-conditioned (the chamber settled on the first reference before the
    profile clock starts: the start the bound assumes; ``precondition=False``: from rest),
    figures over the profile part."""
    cfg = TrialConfig(profile, controller_set=controller_set, plant=plant, ambient_c=20.0,
                      seed=0, preview={**MODES, **EXTRA_MODES}[mode],
                      plant_overrides=overrides or {},
                      precondition=precondition)
    r = simulate(cfg)
    part = r.t_s >= r.profile_start_s
    ref = r.reference_c[part]
    e_true = r.air_true_c[part] - ref
    e_meas = r.air_measured_c[part] - ref
    total, bad = oscillating_windows(e_true, ref, floor_c=-100.0)
    return Row(float(np.abs(e_true).mean()), float(np.abs(e_meas).mean()),
               hold_chatter(ref, r.duty[part]), f'{bad}/{total}')


def trace_table(seeds, hours_36d, plants, chilled=True, precondition=True, beyond=False):
    models = load_models()
    print('Tracking on traces (20 degC ambient, Table 8, sensors with noise, seed 0). MAE true '
          '/ measured air (degC), ratio true MAE / bound and / the warned bound (the start '
          'announced), target 1.5 x bound + 0.02, sigma(d duty) on holds, oscillating flat '
          'windows', flush=True)
    print(f'{"trace":24s} {"bound":>6s} {"warned":>6s} {"target":>6s}  {"plant":8s} '
          f'{"mode":12s} {"true":>6s} {"meas":>6s} {"ratio":>6s} {"r/warn":>6s} {"ok":>3s} '
          f'{"chatter":>7s} {"osc":>5s} {"s/run":>6s}')
    lead_s = PreconditionParams().lead_s if precondition else 0.0
    for name, prof in traces(seeds, hours_36d, chilled, beyond):
        t0 = time.process_time()
        plan = plan_profile(prof, models, PlanParams())
        bound = plan.bound_mae_c
        warned = (plan_profile(prof, models, PlanParams(lead_s=lead_s)).bound_mae_c
                  if lead_s else bound)
        target = 1.5 * bound + 0.02
        rows = {}
        for plant in plants:
            for mode in MODES:
                c0 = time.process_time()
                row = rows[plant, mode] = run(prof, plant, mode, precondition=precondition)
                print(f'{name:24s} {bound:6.3f} {warned:6.3f} {target:6.3f}  {plant:8s} '
                      f'{mode:12s} {row.mae_true:6.3f} {row.mae_meas:6.3f} '
                      f'{row.mae_true / bound:6.2f} {row.mae_true / max(warned, 1e-9):6.2f} '
                      f'{"yes" if row.mae_true <= target else "no":>3s} {row.chatter:7.4f} '
                      f'{row.osc:>5s} {time.process_time() - c0:6.1f}', flush=True)
        if name == 'cold_chain_24h':
            for plant in plants:
                zn = run(prof, plant, 'off', controller_set='baseline-zn',
                         precondition=precondition)
                ours = {m: rows[plant, m].mae_meas for m in ('off', 'preview+duty')}
                print(f'{"":24s} ZN baseline {plant:8s} measured MAE {zn.mae_meas:.3f}: '
                      f'ZN / ours {zn.mae_meas / ours["off"]:.1f}x without preview, '
                      f'{zn.mae_meas / ours["preview+duty"]:.1f}x with preview+duty',
                      flush=True)
        print(f'{"":24s} ({time.process_time() - t0:.0f} s CPU for this trace)', flush=True)


def sweep(delta, modes, precondition=True, trace='cold_chain_24h'):
    from peltier_chamber.core.plant.physical_plant import load_plant_params
    if trace == 'cold_chain_24h':
        prof = load_profile(config_dir() / 'profiles' / 'cold_chain_24h.csv')
    else:
        shapes = dict(beyond_traces() + chilled_room_traces())
        if trace not in shapes:
            raise SystemExit(f'--sweep-trace: {trace!r} is none of cold_chain_24h, '
                             + ', '.join(shapes))
        prof = shapes[trace]
    nominal = load_plant_params()
    print(f'\nSweep: physical plant, each main constant at -+{delta:.0%}, {trace}; MAE '
          'of the true air (degC) and sigma(d duty) on holds; oscillating flat windows',
          flush=True)
    print(f'{"variant":26s} ' + '  '.join(f'{m:>22s}' for m in modes)
          + '   worse than off by')
    variants = [('nominal', {})]
    for c in CONSTANTS:
        for sign in (-1, 1):
            variants.append((f'{c} {sign * delta:+.0%}',
                             {c: getattr(nominal, c) * (1 + sign * delta)}))
    for label, over in variants:
        rows = {m: run(prof, 'physical', m, overrides=over, precondition=precondition)
                for m in modes}
        worst = max(rows[m].mae_true - rows['off'].mae_true for m in modes if m != 'off')
        print(f'{label:26s} ' + '  '.join(
            f'{rows[m].mae_true:6.3f} s{rows[m].chatter:6.4f} {rows[m].osc:>5s}' for m in modes)
            + f'   {worst:+.3f}', flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seeds', default='4:24,7:24,11:48,13:72',
                    help='seed:hours of the seeded traces, comma-separated')
    ap.add_argument('--hours-36d', type=float, default=72.0)
    ap.add_argument('--plants', default='fopdt,physical')
    ap.add_argument('--sweep', action='store_true')
    ap.add_argument('--from-rest', action='store_true',
                    help='no pre-conditioning (the start-up transient counts)')
    ap.add_argument('--no-traces', action='store_true')
    ap.add_argument('--no-chilled', action='store_true', help='no chilled-room traces')
    ap.add_argument('--beyond', action='store_true',
                    help='eight more shapes: heating, across the ambient, diurnal, drift, '
                    'defrost, doors, 2-h steps, a freezer log in the chilled band')
    ap.add_argument('--delta', type=float, default=0.2)
    ap.add_argument('--sweep-modes', default='off,preview,preview+duty',
                    help='controllers of the sweep: off, preview, preview+duty (the default '
                    'trial), no-amplitude (the default without the measured amplitude), '
                    'lowered (the default with the lowered recoverable reference)')
    ap.add_argument('--sweep-trace', default='cold_chain_24h',
                    help='the sweep\'s trace: cold_chain_24h or the name of a --beyond or '
                    'chilled-room shape (e.g. "ripple at 25 C")')
    args = ap.parse_args(argv)
    seeds = [(int(a), float(b)) for a, b in (s.split(':') for s in args.seeds.split(',') if s)]
    if not args.no_traces:
        trace_table(seeds, args.hours_36d, args.plants.split(','), not args.no_chilled,
                    precondition=not args.from_rest, beyond=args.beyond)
    if args.sweep:
        sweep(args.delta, ['off'] + [m for m in args.sweep_modes.split(',') if m != 'off'],
              precondition=not args.from_rest, trace=args.sweep_trace)
    return 0


if __name__ == '__main__':
    sys.exit(main())
