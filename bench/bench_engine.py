"""Offline engine speed: steps/s of the full cascade + plant + sensors (a figure, not a test).

Prints, from one run: the cascade alone, the plant alone, and a whole trial, so the figures can
be read as ratios on a shared machine. Usage: python bench/bench_engine.py [hours]
"""
import sys
import time

from peltier_chamber.core.config import cascade_params, load_models
from peltier_chamber.core.control import CascadeController
from peltier_chamber.core.engine import TrialConfig, simulate
from peltier_chamber.core.plant.fopdt_plant import FopdtPlant, FopdtPlantParams
from peltier_chamber.core.profiles import generate_cold_chain, parse_profile


def rate(fn, n):
    t0 = time.perf_counter()
    fn(n)
    return n / (time.perf_counter() - t0)


def main():
    hours = float(sys.argv[1]) if len(sys.argv) > 1 else 24.0
    n = 200_000
    ctrl = CascadeController(cascade_params())

    def cascade_only(n):
        for k in range(n):
            ctrl.step(float(k), 5.0, 5.0 + 1e-3 * (k % 7), -9.0 + 1e-2 * (k % 5))
    plant = FopdtPlant(FopdtPlantParams.from_models(load_models()))

    def plant_only(n):
        for k in range(n):
            plant.step(-0.8)
    t, v, _ = generate_cold_chain(hours, seed=0)
    text = 'time_s,temperature_c\n' + '\n'.join(f'{a:.0f},{b:.1f}' for a, b in zip(t, v))
    profile = parse_profile(text)
    c_rate = rate(cascade_only, n)
    p_rate = rate(plant_only, n)
    r = simulate(TrialConfig(profile))
    print(f'cascade step alone : {c_rate:12,.0f} steps/s')
    print(f'fopdt plant alone  : {p_rate:12,.0f} steps/s')
    print(f'whole trial        : {r.steps_per_s:12,.0f} steps/s  ({hours:g} h trial, {r.t_s.size} '
          f'samples, {r.wall_s:.2f} s, {r.t_s[-1] / r.wall_s:,.0f}x real time)')
    print(f'trial / cascade    : {r.steps_per_s / c_rate:12.2f}')


if __name__ == '__main__':
    main()
