"""Offline engine: controller + plant + sensors + reference in one loop, far faster than real time.

It uses the same :class:`~peltier_chamber.core.control.CascadeController` the nodes hold, so an
offline trial and a ROS trial run one implementation of the algorithm. Each sample k (time k h):
read the sensors, compute the reference, step the controller, apply the duty for one sample.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from .config import cascade_params
from .control import CascadeController, CascadeParams
from .metrics import Decimator, StreamingMetrics, trial_metrics
from .chamber_sim import PLANTS, ChamberSim, make_plant  # noqa: F401  (re-exported)
from .lockstep import LockstepPlant
from .playback import PREVIEW_STEP_S, Mode, Playback, PreconditionParams, preview_values, resample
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
    precondition: object = False          # bool, or PreconditionParams (core/playback.py)
    preview: object = _D.preview          # bool, or PreviewParams (core/control/preview.py)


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
    profile_start_s: float = 0.0

    @property
    def steps_per_s(self) -> float:
        return self.t_s.size / self.wall_s if self.wall_s > 0 else float('inf')


@dataclass
class StreamedTrial:
    """A trial run in constant memory (:func:`simulate` with ``record='stream'``): the full-rate
    metrics of the measured and the true air (streaming sums, ``core/metrics.py``), and a
    decimated record (min / max / mean per bin) for plots."""

    metrics: dict
    decimated: dict
    samples: int
    wall_s: float
    profile_start_s: float = 0.0

    @property
    def steps_per_s(self) -> float:
        return self.samples / self.wall_s if self.wall_s > 0 else float('inf')


class _Discard:
    """A record :func:`_run` does not keep (a batch keeps reference, air and duty only)."""

    def __setitem__(self, k, value) -> None:
        pass


_DISCARD = _Discard()
_CHUNK = 65536          # rows of a streamed trial's buffers


def _run(plant: LockstepPlant, ctrl: CascadeController, ambient_c, h: float, n: int, ref, out,
         progress: bool, what: str, playback: Playback | None = None, sink=None,
         chunk: int | None = None, stop_profile_s: float = math.inf) -> tuple[float, int]:
    """The sample loop of :func:`simulate` and :func:`simulate_batch`: read the sensors, step
    the cascade, record, apply the duty (the lockstep cycle of ``plant_sim``, without its wall
    clock). Sample k is at time k h. The reference of sample k is ``ref[k]`` (a float, or one per
    scenario) or, with ``playback``, what the playback gives for sample k (the player's path:
    pre-conditioning sees the air measured at sample k - 1, as the ``reference_player`` node
    does); the loop then ends at the sample whose profile time reaches ``stop_profile_s`` (the
    trial's duration counted from the profile's start). ``out`` receives
    (measured air, true air, measured face, face reference, duty, reference) at row k, or at row
    k mod ``chunk`` with ``sink(rows, k0)`` called for every filled chunk. Returns the wall time
    and the number of samples run."""
    air_m, air_t, face_m, face_r, duty, ref_rec = out
    ctrl.set_ambient(ambient_c)
    step = ctrl.step
    chunk = chunk or n
    report_every = max(n // 100, 1)
    start = time.perf_counter()
    readings = plant.readings
    apply = plant.apply
    advance = playback.advance if playback is not None else None
    ahead_of = _preview_reader(ctrl, playback, h)
    prev_air = math.nan
    k0 = 0
    j = 0
    k = 0
    while k < n:
        r = readings()
        s = r.sample
        ya = r.air_c
        yf = r.face_c
        t_k = k * h
        if advance is None:
            rk = ref[k]
        else:
            rk = advance(t_k, prev_air)
            ref_rec[j] = rk
        air_t[j] = s.air_true_c
        if ahead_of is None:
            d = step(t_k, rk, ya, yf)
        else:
            d = step(t_k, rk, ya, yf, reference_ahead=ahead_of())
        air_m[j] = ya
        face_m[j] = yf
        face_r[j] = ctrl.face_reference_c
        duty[j] = d
        apply(d)
        prev_air = ya
        k += 1
        j += 1
        if progress and k % report_every == 0:
            sys.stderr.write(f'\rsimulate: {100 * k / n:5.1f} % ({t_k / 3600:.1f} h{what})')
        if advance is not None and playback.profile_start_s is not None and \
                playback.mode is not Mode.PRECONDITION and playback.profile_time_s >= stop_profile_s:
            break
        if j == chunk and sink is not None:
            sink(j, k0)
            k0 = k
            j = 0
    if j and sink is not None:
        sink(j, k0)
    wall = time.perf_counter() - start
    if progress:
        sys.stderr.write('\rsimulate: 100.0 %' + ' ' * 30 + '\n')
    return wall, k


def _preview_reader(ctrl: CascadeController, playback: Playback | None, h: float):
    """With a preview: a function giving this sample's reference ahead, as the air_loop node
    builds it from the player's reference_preview (PREVIEW_STEP_S spacing, resampled)."""
    if ctrl.outer is None or ctrl.outer.preview is None:
        return None
    if playback is None:
        raise ValueError('simulate: a preview needs the playback path')
    n1 = ctrl.outer.preview.params.horizon_samples + 1
    n10 = preview_values(n1, h)
    preview = playback.preview

    def ahead():
        return resample(preview(n10, PREVIEW_STEP_S), PREVIEW_STEP_S, h, n1)
    return ahead


def _precondition_params(cfg: TrialConfig) -> PreconditionParams:
    return cfg.precondition if isinstance(cfg.precondition, PreconditionParams) else \
        PreconditionParams(enabled=bool(cfg.precondition))


def simulate(cfg: TrialConfig, params: CascadeParams | None = None, progress: bool = False,
             record: str = 'full'):
    """Run one trial; metrics compare the *measured* air with the reference (as a bag would).

    ``record='full'`` (default) keeps every sample (:class:`TrialResult`); ``record='stream'``
    keeps the full-rate metrics and a decimated record only, in constant memory for any trial
    length (:class:`StreamedTrial`). With pre-conditioning (``cfg.precondition``) the trial
    first holds the first reference until settled, and the metrics cover the profile part
    (``metrics['precondition']`` reports the pre-conditioning apart)."""
    if record not in ('full', 'stream'):
        raise ValueError(f"simulate: record = {record!r}: 'full' or 'stream'")
    params = params or cascade_params(cfg.controller_set, **cfg.overrides)
    h = params.air.dt_s
    duration = cfg.duration_s if cfg.duration_s is not None else cfg.profile.duration_s
    pc = _precondition_params(cfg)
    n = int(duration // h) + 1
    n_max = n + (int((pc.timeout_s + pc.lead_s) // h) + 2 if pc.enabled else 0)
    playback = Playback(cfg.profile, cfg.interpolation, pc)
    first_ref = float(cfg.profile.at(0.0, cfg.interpolation))
    air0 = first_ref if cfg.initial_air_c is None else cfg.initial_air_c
    sim = ChamberSim(cfg.plant, dt_s=h, ambient_c=cfg.ambient_c, seed=cfg.seed,
                     initial_air_c=air0, air_sensor=cfg.air_sensor, face_sensor=cfg.face_sensor,
                     doors=cfg.doors, plant_overrides=cfg.plant_overrides)
    plant, ctrl = LockstepPlant(sim), CascadeController(params, _preview_params(cfg, params))
    per_sample = pc.enabled or record == 'stream' or cfg.preview
    if record == 'stream':
        return _simulate_streamed(cfg, plant, ctrl, h, n_max, playback, progress, (n - 1) * h)
    if per_sample:
        bufs = tuple(np.empty(n_max) for _ in range(6))
        wall, done = _run(plant, ctrl, cfg.ambient_c, h, n_max, None, bufs, progress, '',
                          playback=playback, stop_profile_s=(n - 1) * h)
        air_m, air_t, face_m, face_r, duty, ref = (b[:done].copy() for b in bufs)
        t = np.arange(done) * h
    else:
        t = np.arange(n) * h
        ref = playback.series(t)
        air_m, air_t, face_m, face_r, duty = (np.empty(n) for _ in range(5))
        wall, _ = _run(plant, ctrl, cfg.ambient_c, h, n, ref.tolist(),
                       (air_m, air_t, face_m, face_r, duty, _DISCARD), progress, '')
    start = playback.profile_start_s or 0.0
    part = t >= start
    metrics = trial_metrics(air_m[part], ref[part])
    metrics['true_air'] = trial_metrics(air_t[part], ref[part])    # simulation only
    if pc.enabled:
        metrics['precondition'] = {'duration_s': start, 'samples': int((~part).sum()),
                                   'timed_out': playback.precondition_timed_out}
    result = TrialResult(t, ref, air_m, air_t, face_m, face_r, duty, metrics, wall)
    result.profile_start_s = start
    return result


def _preview_params(cfg: TrialConfig, params: CascadeParams):
    """The preview of the trial: ``cfg.preview`` True (both feedforwards, the face reference of
    the air loop and the duty of the face loop, from the cascade's own models and limits: what
    ``--preview`` runs on the graph), a PreviewParams, or False (the paper's pure cascade)."""
    if not cfg.preview:
        return None
    from .control.preview import PreviewParams
    if isinstance(cfg.preview, PreviewParams):
        return cfg.preview
    return PreviewParams.default_trial(params)


def _simulate_streamed(cfg, plant, ctrl, h, n_max, playback, progress, stop_profile_s
                       ) -> StreamedTrial:
    ch = min(_CHUNK, n_max)
    bufs = tuple(np.empty(ch) for _ in range(6))
    air_m, air_t, face_m, face_r, duty, ref = bufs
    measured, true_air = StreamingMetrics(), StreamingMetrics()
    names = ('reference', 'air', 'air_true', 'face', 'face_reference', 'duty')
    dec = Decimator(names, max_bins=4000, bin_s=h, t0_s=0.0)

    def sink(rows: int, k0: int) -> None:
        t = (k0 + np.arange(rows)) * h
        start = playback.profile_start_s
        sl = slice(0, rows)
        if start is None:
            part = np.zeros(rows, dtype=bool)
        else:
            part = t >= start
        measured.add(ref[sl][part], air_m[sl][part])
        true_air.add(ref[sl][part], air_t[sl][part])
        dec.add(t, {'reference': ref[sl], 'air': air_m[sl], 'air_true': air_t[sl],
                    'face': face_m[sl], 'face_reference': face_r[sl], 'duty': duty[sl]})
    wall, done = _run(plant, ctrl, cfg.ambient_c, h, n_max, None, bufs, progress, '',
                      playback=playback, sink=sink, chunk=ch, stop_profile_s=stop_profile_s)
    metrics = measured.result()
    metrics['true_air'] = true_air.result()
    start = playback.profile_start_s or 0.0
    if playback.precondition.enabled:
        metrics['precondition'] = {'duration_s': start, 'samples': int(round(start / h)),
                                   'timed_out': playback.precondition_timed_out}
    return StreamedTrial(metrics, dec.series(), done, wall, start)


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
           'plant_overrides', 'doors', 'precondition', 'preview')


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
    if base.preview:
        raise ValueError('simulate_batch: a batch runs the pure cascade (preview=False); the '
                         'preview follows each scenario\'s playback: use simulate')
    if base.precondition:
        raise ValueError('simulate_batch: a batch runs without pre-conditioning (its scenarios '
                         'would start their profiles at different samples); use simulate')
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
    wall, _ = _run(LockstepPlant(sim), CascadeController(params), ambient, h, n, ref,
                   (air_m, _DISCARD, _DISCARD, _DISCARD, duty, _DISCARD), progress,
                   f', {len(cfgs)} scenarios')
    metrics = [trial_metrics(air_m[:, b], ref[:, b]) for b in range(len(cfgs))]
    return BatchResult(t, ref, air_m, duty, metrics, wall)
