"""The simulated chamber as the controllers see it: plant + sensors + sample clock.

One object is shared by the offline engine (:mod:`peltier_chamber.core.engine`) and the
``plant_sim`` node, so both produce the same samples from the same seed: at sample k (time
k * dt_s) :meth:`ChamberSim.sample` reads the sensors (air first, then face: the order of the
random draws is part of the determinism contract), and :meth:`ChamberSim.apply` holds the duty
for one sample and advances the plant to sample k + 1.

A sequence of seeds (with, optionally, one ambient and one initial air temperature per
scenario) makes a batch: the same plant and sensor classes hold arrays of shape (B,), and
scenario b samples what a single ChamberSim with seed b samples.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .plant.sensors import AIR_SHTC3, FACE_NTC, SensorParams, make_sensor

PLANTS = ('physical', 'fopdt')


def make_plant(name: str, dt_s: float, ambient_c: float, **overrides):
    """A plant by name: 'physical' (the nonlinear plant of eqs 12-16, ``config/plant.yaml``;
    ``overrides`` replace its parameters, e.g. ``load_mass_kg=4.0``) or 'fopdt' (the identified
    switched FOPDT cascade of Table 5)."""
    if name == 'physical':
        from .plant.physical_plant import PhysicalPlant, load_plant_params
        return PhysicalPlant(load_plant_params(dt_s=dt_s, **overrides), ambient_c)
    if name == 'fopdt':
        if overrides:
            raise ValueError(f"plant 'fopdt' takes no parameters (got {sorted(overrides)})")
        from .config import load_models
        from .plant.fopdt_plant import FopdtPlant, FopdtPlantParams
        return FopdtPlant(FopdtPlantParams.from_models(load_models(), dt_s), ambient_c)
    raise ValueError(f'plant {name!r}: must be one of {PLANTS}')


@dataclass(frozen=True)
class Sample:
    """Sample k: measured values as published, true values for the record."""

    k: int
    t_s: float
    air_c: float
    face_c: float
    air_true_c: float
    face_true_c: float


class ChamberSim:
    """Plant + seeded sensors on a fixed sample grid."""

    def __init__(self, plant: str = 'fopdt', *, dt_s: float = 1.0, ambient_c: float = 20.0,
                 seed: int = 0, initial_air_c: float | None = None,
                 air_sensor: SensorParams = AIR_SHTC3,
                 face_sensor: SensorParams = FACE_NTC, doors=(), plant_overrides=None) -> None:
        if not (math.isfinite(dt_s) and dt_s > 0):
            raise ValueError(f'ChamberSim.dt_s = {dt_s!r}: must be a finite number > 0')
        self.dt_s = dt_s
        self.plant_name = plant
        self.plant = make_plant(plant, dt_s, ambient_c, **(plant_overrides or {}))
        # door openings: (start_s, duration_s) pairs; a plant without doors refuses them
        self.doors = tuple((float(a), float(b)) for a, b in doors)
        if self.doors and not hasattr(self.plant, 'door_open'):
            raise ValueError(f'plant {plant!r} has no door model; door openings need '
                             "plant 'physical'")
        air0 = ambient_c if initial_air_c is None else initial_air_c
        self.batch = not isinstance(seed, (int, np.integer))
        if self.batch:
            seeds = [int(x) for x in seed]
            width = len(seeds)
            ambient_c = np.broadcast_to(np.asarray(ambient_c, dtype=float), (width,)).copy()
            air0 = np.broadcast_to(np.asarray(air0, dtype=float), (width,)).copy()
            air_seed, face_seed = [2 * x + 1 for x in seeds], [2 * x + 2 for x in seeds]
        else:
            air_seed, face_seed = seed * 2 + 1, seed * 2 + 2
        self.plant.reset(ambient_c, face_c=ambient_c, air_c=air0)
        self._air = make_sensor(air_sensor, seed=air_seed)
        self._face = make_sensor(face_sensor, seed=face_seed)
        self.k = 0

    @property
    def ambient_c(self) -> float:
        return self.plant.ambient_c

    @property
    def t_s(self) -> float:
        return self.k * self.dt_s

    def sample(self) -> Sample:
        """Sensor readings at the current sample (call once per sample)."""
        p = self.plant
        air = self._air.measure(p.air_c)
        face = self._face.measure(p.face_c)
        return Sample(self.k, self.k * self.dt_s, air, face, p.air_c, p.face_c)

    @property
    def relative_humidity(self) -> float:
        """Chamber RH (fraction), NaN for a plant without a humidity state."""
        return getattr(self.plant, 'relative_humidity', math.nan)

    def apply(self, duty: float) -> None:
        """Hold ``duty`` (signed, + heats; NaN counts as 0) for one sample and advance."""
        if self.doors:
            t = self.k * self.dt_s
            self.plant.door_open = any(a <= t < a + b for a, b in self.doors)
        self.plant.step(duty)
        self.k += 1
