"""One trial specification: what a trial plays, on which chamber, with which controller.

:class:`TrialSpec` holds the defaults shared by ``peltier-chamber simulate``, ``peltier-chamber
run`` and ``chamber_bringup`` (the same command line gives the same trial in the offline engine
and in the ROS graph), validates itself naming the command-line option of each field, and is
what ``trial.json`` records. The engine's :class:`~peltier_chamber.core.engine.TrialConfig` and
the graph's ``ChamberSpec`` are built from it; :func:`add_trial_arguments` gives every parser the
same options with the same defaults.

>>> TrialSpec().plant, TrialSpec().ambient_c
('physical', 20.0)
>>> TrialSpec(ambient_c=200.0)
Traceback (most recent call last):
...
peltier_chamber.core.errors.ConfigError: --ambient 200.0: the ambient must be in [-40, 60] °C
"""
from __future__ import annotations

import argparse
import math
from dataclasses import asdict, dataclass, fields

from .errors import ConfigError

HARDWARE_FACE_MAX_C = 60.0
"""The face reference limit on hardware (``air_loop`` ``face_max_c``, set by ``chamber_bringup
--plant hardware``): 5 degC under the device's 65 degC face interlock (firmware/core), which
stops the modules; the simulated chamber's face limit is the paper's 165 degC. The ceiling of
``check-profile`` (core/plant/authority.py) keeps it too."""

SIM_PLANTS = ('physical', 'fopdt')
INTERPOLATIONS = ('linear', 'hold')


@dataclass(frozen=True)
class TrialSpec:
    """A trial: profile (a CSV path; empty: the bundled 24-h trace), controller set of
    ``config/controllers.yaml``, plant (``physical``, ``fopdt`` or ``hardware``), ambient (°C),
    seed of every random source, interpolation between profile samples, duration (None: the
    profile's), initial air (None: the first reference), product load (kg), real-time factor
    (0: as fast as possible), preview feedforward on/off (on: the feedforward of the known
    trace in both loops, ``docs/tracking.md``; off: the paper's pure cascade), and
    pre-conditioning on/off (on: the chamber settles on the first reference before the
    profile clock starts, ``docs/node_graph.md``; off: the profile starts at once)."""

    profile: str = ''
    controller_set: str = 'optimized'
    plant: str = 'physical'
    ambient_c: float = 20.0
    seed: int = 0
    interpolation: str = 'linear'
    duration_s: float | None = None
    initial_air_c: float | None = None
    load_kg: float = 0.0
    real_time_factor: float = 0.0
    preview: bool = True
    precondition: bool = True

    def __post_init__(self) -> None:
        def bad(option, value, allowed):
            raise ConfigError(f'{option} {value!r}: {allowed}')
        if self.plant not in SIM_PLANTS + ('hardware',):
            bad('--plant', self.plant, f'one of {SIM_PLANTS + ("hardware",)}')
        if not (isinstance(self.ambient_c, (int, float)) and -40.0 <= self.ambient_c <= 60.0):
            bad('--ambient', self.ambient_c, 'the ambient must be in [-40, 60] °C')
        if not (isinstance(self.seed, int) and 0 <= self.seed < 2**31):
            bad('--seed', self.seed, 'an integer in [0, 2^31)')
        if self.interpolation not in INTERPOLATIONS:
            bad('--interpolation', self.interpolation, f'one of {INTERPOLATIONS}')
        if self.duration_s is not None and not (math.isfinite(self.duration_s)
                                                and self.duration_s > 0):
            bad('--duration-h', self.duration_s / 3600.0 if math.isfinite(self.duration_s)
                else self.duration_s, 'a duration > 0 h')
        if self.initial_air_c is not None and not (-40.0 <= self.initial_air_c <= 100.0):
            bad('--initial-air', self.initial_air_c, 'in [-40, 100] °C')
        if not (math.isfinite(self.load_kg) and 0.0 <= self.load_kg <= 1000.0):
            bad('--load-kg', self.load_kg, 'a product load in [0, 1000] kg')
        if self.load_kg and self.plant != 'physical':
            bad('--load-kg', self.load_kg, f'a product load needs --plant physical (not '
                f'{self.plant})')
        if not (math.isfinite(self.real_time_factor) and self.real_time_factor >= 0):
            bad('--real-time-factor', self.real_time_factor,
                '0 (as fast as possible) or a factor > 0')

    @property
    def profile_path(self) -> str:
        if self.profile:
            return str(self.profile)
        from .config import config_dir
        return str(config_dir() / 'profiles' / 'cold_chain_24h.csv')

    def load_profile(self, limits=None):
        """The validated profile (refused with file, line and reason)."""
        from .profiles import load_profile
        return load_profile(self.profile_path, limits) if limits else load_profile(
            self.profile_path)

    def duration_warning(self, profile, source: str = '--duration-h') -> str | None:
        """A line for a ``--duration-h`` longer than the profile (the trial runs on, the
        reference held at the profile's last value); None when it is not. ``source``: where
        the length came from, in the line."""
        if self.duration_s is None or self.duration_s <= profile.duration_s + 1e-9:
            return None
        past = (self.duration_s - profile.duration_s) / 3600.0
        last = float(profile.temperature_c[-1])
        return (f'the trial ({self.duration_s / 3600.0:g} h: {source}) runs {past:.2f} h '
                f'past the end of the profile '
                f'({profile.duration_s / 3600.0:.2f} h): the reference holds its last value, '
                f'{last:.2f} °C, for those hours')

    def authority_warning(self, profile) -> str | None:
        """A line for a profile that goes beyond what the chamber can hold at this trial's
        ambient (below the floor: the lowest air any duty holds; above the ceiling); None when
        it does not. The physical plant's authority (with the trial's load) for ``physical``
        and ``hardware``, the identified model's (Table 5: the air at the coldest / hottest
        reachable face) for ``fopdt``."""
        from .config import cascade_params
        lo_t, hi_t = float(profile.temperature_c.min()), float(profile.temperature_c.max())
        cascade = cascade_params()
        if self.plant == 'fopdt':
            # the recoverable reference's floor, and its ceiling (core/control/preview.py)
            from .control.preview import PreviewFeedforward, PreviewParams
            floor, ceiling = PreviewFeedforward(PreviewParams.from_cascade(cascade),
                                                float(self.ambient_c)).air_range_c
        else:
            from .plant.authority import chamber_authority
            from .plant.physical_plant import load_plant_params
            if not -30.0 <= self.ambient_c <= 50.0:      # beyond the authority's model
                return None
            # the face limit the air loop keeps: the device's on hardware, Table 5's else
            face_max = (HARDWARE_FACE_MAX_C if self.plant == 'hardware'
                        else cascade.air.face_max_c)
            a = chamber_authority(load_plant_params(load_mass_kg=self.load_kg),
                                  float(self.ambient_c), points=3, window_s=60.0,
                                  face_max_c=face_max)
            floor, ceiling = a.lowest_c, a.highest_c
        said = []
        if lo_t < floor:
            said.append(f'down to {lo_t:.2f} °C, below the lowest air the chamber holds '
                        f'({floor:.2f} °C)')
        if hi_t > ceiling:
            said.append(f'up to {hi_t:.2f} °C, above the highest ({ceiling:.2f} °C)')
        if not said:
            return None
        return (f'the profile goes {" and ".join(said)} at {self.ambient_c:g} °C ambient '
                f'({self.plant} plant): the air cannot follow it there, and the metrics count '
                'that error (check-profile says where and by how much)')

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict, source: str = 'trial.json') -> 'TrialSpec':
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ConfigError(f'{source}: unknown trial field(s) {unknown}')
        # a field missing from an older file takes the value trials had before it existed,
        # not today's default (a resumed trial keeps its controller)
        return cls(**{**ABSENT_BEFORE, **data})

    def engine_config(self, **extra):
        """The offline engine's :class:`~peltier_chamber.core.engine.TrialConfig` of this trial."""
        from .engine import TrialConfig
        if self.plant not in SIM_PLANTS:
            raise ConfigError(f'--plant {self.plant}: the offline engine simulates one of '
                              f'{SIM_PLANTS}')
        return TrialConfig(self.load_profile(), controller_set=self.controller_set,
                           plant=self.plant, ambient_c=self.ambient_c, seed=self.seed,
                           interpolation=self.interpolation, duration_s=self.duration_s,
                           initial_air_c=self.initial_air_c,
                           plant_overrides={'load_mass_kg': self.load_kg} if self.load_kg else {},
                           preview=self.preview, precondition=self.precondition, **extra)


DEFAULT = TrialSpec()

# what a trial.json without the field ran with: the preview became a field (and the default,
# 21 Dec 2026) after trials without it had been recorded with the pure cascade; likewise
# pre-conditioning (the default since 24 Dec 2026)
ABSENT_BEFORE = {'preview': False, 'precondition': False}


def add_trial_arguments(ap: argparse.ArgumentParser, plants=SIM_PLANTS) -> None:
    """The trial options shared by ``simulate``, ``run`` and ``chamber_bringup`` (defaults from
    :class:`TrialSpec`); ``plants`` lists what this command accepts for ``--plant``."""
    d = DEFAULT
    ap.add_argument('--profile', default=d.profile,
                    help='profile CSV (default: the bundled 24-h cold-chain trace)')
    ap.add_argument('--controller', default=d.controller_set, help='parameter set of '
                    'config/controllers.yaml: optimized (Table 8), baseline-zn, baseline-simc, ...')
    helps = {'physical': 'physical: the nonlinear plant of eqs 12-16 (config/plant.yaml, default)',
             'fopdt': 'fopdt: the identified switched FOPDT plant of Table 5',
             'hardware': "hardware: the chamber's ESP32 on --port"}
    ap.add_argument('--plant', default=d.plant, choices=list(plants),
                    help='; '.join(helps[p] for p in plants))
    ap.add_argument('--ambient', type=float, default=d.ambient_c, help='ambient temperature, °C')
    ap.add_argument('--seed', type=int, default=d.seed)
    ap.add_argument('--interpolation', default=d.interpolation, choices=list(INTERPOLATIONS))
    ap.add_argument('--duration-h', type=float, help='stop after this many hours')
    ap.add_argument('--load-kg', type=float, default=d.load_kg, help='product load in the '
                    'chamber, kg (physical plant; the paper validated with ~4 kg of tomatoes)')
    ap.add_argument('--preview', action='store_true',
                    help='the feedforward from the known trace in both loops of the cascade '
                    '(docs/tracking.md; the default)')
    ap.add_argument('--no-preview', action='store_true',
                    help="the paper's pure cascade, without the feedforward")
    ap.add_argument('--precondition', action='store_true',
                    help='bring the chamber to the first reference and hold it until settled '
                    '(±0.2 °C for 10 min), then announce the start 20 min ahead to the '
                    'preview before the profile clock starts (the default)')
    ap.add_argument('--no-precondition', action='store_true',
                    help='start the profile clock at once, from the chamber as it is')


# the trial's fields a resume keeps as they were made, besides profile, controller and plant:
# (field, option as a refusal names it, argparse dest of add_trial_arguments)
KEPT_BY_A_RESUME = (('ambient_c', '--ambient', 'ambient'), ('seed', '--seed', 'seed'),
                    ('interpolation', '--interpolation', 'interpolation'),
                    ('load_kg', '--load-kg', 'load_kg'),
                    ('duration_s', '--duration-h (in s)', 'duration_h'))


def kept_options_given(spec: TrialSpec, given) -> dict:
    """``{field: (option, value)}`` of :data:`KEPT_BY_A_RESUME` that a resuming command set
    (``given(field, dest)``), its value from ``spec`` (the command's own trial): what
    ``plan_resume(..., given=...)`` refuses when it differs from the trial."""
    return {field: (option, getattr(spec, field)) for field, option, dest in KEPT_BY_A_RESUME
            if given(field, dest)}


def preview_flags_given(args) -> dict:
    """``{'preview': (flag, value), 'precondition': (flag, value)}`` for the on / off flag
    pairs the command gave (``--preview`` / ``--no-preview``, ``--precondition`` /
    ``--no-precondition``: store_true flags, set only when given), for
    ``plan_resume(..., given=...)``."""
    out = {}
    for field, flag, value in (('preview', '--preview', True),
                               ('preview', '--no-preview', False),
                               ('precondition', '--precondition', True),
                               ('precondition', '--no-precondition', False)):
        if getattr(args, flag[2:].replace('-', '_'), False):
            out[field] = (flag, value)
    return out


def spec_from_args(args, **extra) -> TrialSpec:
    """The :class:`TrialSpec` of parsed :func:`add_trial_arguments` options."""
    duration = args.duration_h
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise ConfigError(f'--duration-h {duration!r}: a duration > 0 h')
    return TrialSpec(profile=args.profile, controller_set=args.controller, plant=args.plant,
                     ambient_c=args.ambient, seed=args.seed, interpolation=args.interpolation,
                     duration_s=duration * 3600.0 if duration is not None else None,
                     load_kg=args.load_kg, preview=not args.no_preview,
                     precondition=(False if getattr(args, 'no_precondition', False) else
                                   True if getattr(args, 'precondition', False) else
                                   DEFAULT.precondition),
                     real_time_factor=getattr(args, 'real_time_factor', DEFAULT.real_time_factor),
                     **extra)
