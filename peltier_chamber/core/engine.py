"""Offline engine: controller + plant + sensors + reference in one loop, far faster than real time.

It uses the same :class:`~peltier_chamber.core.control.CascadeController` the nodes hold, so an
offline trial and a ROS trial run one implementation of the algorithm. Each sample k (time k h):
read the sensors, compute the reference, step the controller, apply the duty for one sample.
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field

import numpy as np

from .config import cascade_params
from .control import CascadeController, CascadeParams
from .metrics import trial_metrics
from .chamber_sim import PLANTS, ChamberSim, make_plant  # noqa: F401  (re-exported)
from .lockstep import LockstepPlant
from .playback import Playback
from .plant.sensors import AIR_SHTC3, FACE_NTC, SensorParams
from .profiles import Profile
from .trial_spec import DEFAULT as _D


@dataclass(frozen=True)
class TrialConfig:
    """What the engine runs: a :class:`~peltier_chamber.core.trial_spec.TrialSpec` resolved (its
    profile loaded; :meth:`TrialSpec.engine_config`), with the engine-only settings (sensor
    models, cascade and plant overrides, door openings). Defaults are the TrialSpec's."""

    profile: Profile
    controller_set: str = _D.controller_set
    plant: str = _D.plant
    ambient_c: float = _D.ambient_c
    seed: int = _D.seed
    interpolation: str = _D.interpolation
    air_sensor: SensorParams = AIR_SHTC3
    face_sensor: SensorParams = FACE_NTC
    duration_s: float | None = None
    initial_air_c: float | None = None   # default: the reference at t = 0
    overrides: dict = field(default_factory=dict)          # cascade settings
    plant_overrides: dict = field(default_factory=dict)    # e.g. {'load_mass_kg': 4.0}
    doors: tuple = ()                                      # ((start_s, duration_s), ...)


@dataclass
class TrialResult:
    t_s: np.ndarray
    reference_c: np.ndarray
    air_measured_c: np.ndarray
    air_true_c: np.ndarray
    face_measured_c: np.ndarray
    face_reference_c: np.ndarray
    duty: np.ndarray
    metrics: dict
    wall_s: float

    @property
    def steps_per_s(self) -> float:
        return self.t_s.size / self.wall_s if self.wall_s > 0 else float('inf')


class _Discard:
    """A record :func:`_run` does not keep (a batch keeps reference, air and duty only)."""

    def __setitem__(self, k, value) -> None:
        pass


_DISCARD = _Discard()


def _run(plant: LockstepPlant, ctrl: CascadeController, ambient_c, t: np.ndarray, ref, out,
         progress: bool, what: str) -> float:
    """The sample loop of :func:`simulate` and :func:`simulate_batch`: read the sensors, step
    the cascade, record, apply the duty (the lockstep cycle of ``plant_sim``, without its wall
    clock). ``ref[k]`` is the reference of sample k (a float, or one per scenario); ``out``
    receives (measured air, true air, measured face, face reference, duty) at row k. Returns
    the wall time of the loop."""
    air_m, air_t, face_m, face_r, duty = out
    ctrl.set_ambient(ambient_c)
    n = t.size
    step = ctrl.step
    t_l = t.tolist()
    report_every = max(n // 100, 1)
    start = time.perf_counter()
    readings = plant.readings
    apply = plant.apply
    for k in range(n):
        r = readings()
        s = r.sample
        ya = r.air_c
        yf = r.face_c
        air_t[k] = s.air_true_c
        d = step(t_l[k], ref[k], ya, yf)
        air_m[k] = ya
        face_m[k] = yf
        face_r[k] = ctrl.face_reference_c
        duty[k] = d
        apply(d)
        if progress and k % report_every == 0:
            sys.stderr.write(f'\rsimulate: {100 * k / n:5.1f} % ({t_l[k] / 3600:.1f} h{what})')
    wall = time.perf_counter() - start
    if progress:
        sys.stderr.write('\rsimulate: 100.0 %' + ' ' * 30 + '\n')
    return wall


def simulate(cfg: TrialConfig, params: CascadeParams | None = None, progress: bool = False
             ) -> TrialResult:
    """Run one trial; metrics compare the *measured* air with the reference (as a bag would)."""
    params = params or cascade_params(cfg.controller_set, **cfg.overrides)
    h = params.air.dt_s
    duration = cfg.duration_s if cfg.duration_s is not None else cfg.profile.duration_s
    n = int(duration // h) + 1
    t = np.arange(n) * h
    ref = Playback(cfg.profile, cfg.interpolation).series(t)
    air0 = float(ref[0]) if cfg.initial_air_c is None else cfg.initial_air_c
    sim = ChamberSim(cfg.plant, dt_s=h, ambient_c=cfg.ambient_c, seed=cfg.seed,
                     initial_air_c=air0, air_sensor=cfg.air_sensor, face_sensor=cfg.face_sensor,
                     doors=cfg.doors, plant_overrides=cfg.plant_overrides)
    air_m, air_t, face_m, face_r, duty = (np.empty(n) for _ in range(5))
    wall = _run(LockstepPlant(sim), CascadeController(params), cfg.ambient_c, t, ref.tolist(),
                (air_m, air_t, face_m, face_r, duty), progress, '')
    return TrialResult(t, ref, air_m, air_t, face_m, face_r, duty,
                       trial_metrics(air_m, ref), wall)


@dataclass
class BatchResult:
    """A batch of trials run as one: arrays of shape (samples, scenarios)."""

    t_s: np.ndarray
    reference_c: np.ndarray
    air_measured_c: np.ndarray
    duty: np.ndarray
    metrics: list
    wall_s: float

    @property
    def scenarios(self) -> int:
        return self.duty.shape[1]

    @property
    def scenario_steps_per_s(self) -> float:
        return self.duty.size / self.wall_s if self.wall_s > 0 else float('inf')


# what the scenarios of one batch must share (one controller, one plant model, one clock)
_SHARED = ('controller_set', 'plant', 'air_sensor', 'face_sensor', 'overrides',
           'plant_overrides', 'doors')


def simulate_batch(cfgs: list[TrialConfig], params: CascadeParams | None = None,
                   progress: bool = False) -> BatchResult:
    """Many scenarios at once, numpy-vectorised over the batch, with the classes
    :func:`simulate` uses, so scenario b equals ``simulate(cfgs[b])`` to rounding (numpy's
    vectorised exp / log in the NTC model can differ from math's in the last bit; over the
    bundled 24-h trace the duties agree within 2e-14). Scenarios may differ in
    profile, seed, ambient and initial air temperature; they share the controller, the plant
    model, the sensor models, the door events and the duration (the longest profile's unless
    ``duration_s`` is set; shorter profiles hold their last value). A batch does not simulate
    sensor faults: a non-finite reading is an error."""
    if not cfgs:
        raise ValueError('simulate_batch: no scenarios')
    base = cfgs[0]
    for i, c in enumerate(cfgs[1:], start=1):
        for name in _SHARED:
            if getattr(c, name) != getattr(base, name):
                raise ValueError(f'simulate_batch: scenario {i} differs from scenario 0 in '
                                 f'{name} ({getattr(c, name)!r} vs {getattr(base, name)!r}); a '
                                 f'batch shares {", ".join(_SHARED)}')
    params = params or cascade_params(base.controller_set, **base.overrides)
    h = params.air.dt_s
    durations = {c.duration_s if c.duration_s is not None else c.profile.duration_s
                 for c in cfgs}
    duration = max(durations)
    n = int(duration // h) + 1
    t = np.arange(n) * h
    ref = np.column_stack([Playback(c.profile, c.interpolation).series(t) for c in cfgs])
    air0 = np.array([float(ref[0, b]) if c.initial_air_c is None else c.initial_air_c
                     for b, c in enumerate(cfgs)])
    ambient = np.array([c.ambient_c for c in cfgs], dtype=float)
    sim = ChamberSim(base.plant, dt_s=h, ambient_c=ambient, seed=[c.seed for c in cfgs],
                     initial_air_c=air0, air_sensor=base.air_sensor,
                     face_sensor=base.face_sensor, doors=base.doors,
                     plant_overrides=base.plant_overrides)
    air_m = np.empty((n, len(cfgs)))
    duty = np.empty((n, len(cfgs)))
    wall = _run(LockstepPlant(sim), CascadeController(params), ambient, t, ref,
                (air_m, _DISCARD, _DISCARD, _DISCARD, duty), progress, f', {len(cfgs)} scenarios')
    metrics = [trial_metrics(air_m[:, b], ref[:, b]) for b in range(len(cfgs))]
    return BatchResult(t, ref, air_m, duty, metrics, wall)
