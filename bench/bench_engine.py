"""Offline engine speed and memory (figures, not a test).

Prints, from one run: the cascade alone, each plant alone, and a whole trial on each plant, so the
figures read as ratios on a shared machine; then the peak memory of the trial's arrays; then the
batch mode (``simulate_batch``: scenarios of seeded sensors and ambients as one vectorised run)
at several batch sizes, in scenario-steps/s and as a ratio to the single trial of the same run.
Usage: python bench/bench_engine.py [hours] [batch_hours]   (864 = the 36-day trial at 1 s)
       python bench/bench_engine.py --stream [hours]   the streamed record (record='stream'):
       peak RSS of a fresh process for the full and the streamed record of the same trial
"""
import subprocess
import sys
import time
import resource

from peltier_chamber.core.chamber_sim import make_plant
from peltier_chamber.core.config import cascade_params
from peltier_chamber.core.control import CascadeController
from peltier_chamber.core.engine import TrialConfig, simulate, simulate_batch
from peltier_chamber.core.profiles import generate_cold_chain, parse_profile


def rate(fn, n):
    t0 = time.perf_counter()
    fn(n)
    return n / (time.perf_counter() - t0)


def _one_trial(mode: str, hours: float) -> None:
    t, v, _ = generate_cold_chain(hours, seed=0, interval_min=15.0 if hours > 48 else 5.0)
    text = 'time_s,temperature_c\n' + '\n'.join(f'{a:.0f},{b:.1f}' for a, b in zip(t, v))
    profile = parse_profile(text)
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    r = simulate(TrialConfig(profile, plant='physical', preview=False), record=mode)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    n = r.samples if mode == 'stream' else r.t_s.size
    print(f'{mode:6s} record, {hours:g} h physical: {n} samples, {n / r.wall_s:,.0f} steps/s, '
          f'MAE {r.metrics["mae"]:.5f} degC; peak RSS {peak / 1024:,.0f} MiB (imports and '
          f'profile {base / 1024:,.0f} MiB, the trial {(peak - base) / 1024:,.0f} MiB)')


def main():
    if sys.argv[1:2] == ['--one']:
        return _one_trial(sys.argv[2], float(sys.argv[3]))
    if sys.argv[1:2] == ['--stream']:
        hours = sys.argv[2] if len(sys.argv) > 2 else '864'
        for mode in ('stream', 'full'):
            subprocess.run([sys.executable, __file__, '--one', mode, hours], check=True)
        return
    hours = float(sys.argv[1]) if len(sys.argv) > 1 else 24.0
    n = 200_000
    ctrl = CascadeController(cascade_params())

    def cascade_only(n):
        for k in range(n):
            ctrl.step(float(k), 5.0, 5.0 + 1e-3 * (k % 7), -9.0 + 1e-2 * (k % 5))
    c_rate = rate(cascade_only, n)
    print(f'cascade step alone      : {c_rate:12,.0f} steps/s')
    for name in ('fopdt', 'physical'):
        plant = make_plant(name, 1.0, 20.0)
        print(f'{name:9s} plant alone   : {rate(lambda n: [plant.step(-0.8) for _ in range(n)], n):12,.0f} steps/s')
    t, v, _ = generate_cold_chain(hours, seed=0, interval_min=15.0 if hours > 48 else 5.0)
    text = 'time_s,temperature_c\n' + '\n'.join(f'{a:.0f},{b:.1f}' for a, b in zip(t, v))
    profile = parse_profile(text)
    single = {}
    for name in ('fopdt', 'physical'):
        r = simulate(TrialConfig(profile, plant=name, preview=False))   # the paper's cascade
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024   # whole process
        print(f'whole trial, {name:8s}  : {r.steps_per_s:12,.0f} steps/s  ({hours:g} h, '
              f'{r.t_s.size} samples, {r.wall_s:.1f} s, {r.t_s[-1] / r.wall_s:,.0f}x real time, '
              f'{r.steps_per_s / c_rate:.2f} x the cascade alone); peak RSS of the process '
              f'{peak / 2**20:,.0f} MiB')
        single[name] = r.steps_per_s
        rp = simulate(TrialConfig(profile, plant=name))        # the default: with the preview
        print(f'whole trial, {name:8s}  : {rp.steps_per_s:12,.0f} steps/s with the preview '
              f'(the default trial; {rp.steps_per_s / r.steps_per_s:.2f} x without)')
    batch_h = float(sys.argv[2]) if len(sys.argv) > 2 else 2.0
    for name in ('fopdt', 'physical'):
        for size in (64, 256, 1024, 4096):
            cfgs = [TrialConfig(profile, plant=name, seed=s, ambient_c=15.0 + 10.0 * s / size,
                                duration_s=batch_h * 3600, preview=False) for s in range(size)]
            b = simulate_batch(cfgs)
            r = b.scenario_steps_per_s
            print(f'batch, {name:8s} x {size:5d}: {r:12,.0f} scenario-steps/s  ({batch_h:g} h '
                  f'each, {b.wall_s:.1f} s, {r / single[name]:.1f} x the single trial)')


if __name__ == '__main__':
    main()
