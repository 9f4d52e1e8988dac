"""The cascade of the paper's section 2.5 (``docs/controller.md``): outer air loop C_T, inner face loops C_Dh / C_Dc.

* :class:`AirLoop` (outer, the ``air_loop`` node): chamber air temperature -> module-face
  temperature reference, limited to the face limits (the paper's -15...165 degC). When the inner
  loop saturates, the outer loop is back-calculated from the face temperature actually reached,
  not the one it asked for, and its Smith predictor is fed that face temperature.
* :class:`FaceLoop` (inner, the ``face_loop`` node): face reference -> signed duty in [-1, 1]
  (+ heats), with a heating controller C_Dh (duty in [0, 1]) and a cooling controller C_Dc
  (duty in [-1, 0]) sharing one Smith predictor whose model switches with the branch.
* :class:`CascadeController` composes both with one ``step(t_s, reference_c, air_c, face_c)``
  per sample, for the offline engine.

Branch switching
----------------
The signal is the face reference relative to the *neutral* face temperature, the one the face
settles to at zero duty (the ambient temperature on the heatsink side: Table 5's inner models
are referred to that D = 0 state), first-order filtered over ``switch_filter_s``:
``s = LPF(face_ref - neutral)``. Its sign is the sign of the steady-state duty the reference
needs, so it says which branch has authority; it is built from the outer loop's output, which
the Smith filter has already smoothed, and not from the face measurement, the noisiest signal of
the chamber (NTC through a 12-bit ADC). A change heating -> cooling needs all of

1. ``s < -hysteresis_c/2`` (the 0.5 degC band, centred on neutral),
2. the active controller requesting action of the other sign (unclipped output <= 0), so the
   applied duty is already 0 and the new branch starts from 0: bumpless,
3. at least ``min_dwell_s`` since the last change (bounds the switching rate under any noise),

and symmetrically cooling -> heating. The inactive controller tracks the applied output every
sample (:meth:`TwoDofPid.reset`), so at a switch the duty moves by the new law's own increment.

Bad numbers
-----------
A non-finite or stale (older than ``max_age_s``) measurement or reference gives zero duty and a
fault flag on that step (``docs/controller.md``, "Bad numbers"); no controller state is updated from it, the Smith model
records the zero input that was applied, and the loop re-initialises bumplessly when valid data
returns. So does an implausible measurement (``core/control/plausibility.py``): a reading
stuck bit for bit for longer than ``plausibility.stuck_after_s``, or one further from the last
valid reading than ``plausibility.max_rate_c_per_s`` allows (a spike: that one sample). Time
that does not increase is refused with :class:`ValueError`.

Gaps
----
A sample more than ``2 * dt_s`` after the previous one (the link to the chamber was lost, the
device's watchdog has held zero duty meanwhile) re-initialises the loop as after a fault: the
inner loop restarts from the zero duty the device applied, the outer one from the measured face,
so control resumes without a duty step. :attr:`resumes` counts these.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import Enum
from typing import NamedTuple

import numpy as np

from ..arrays import all_finite, any_true, clip, is_batch, where
from ..errors import is_finite_number, require
from ..fopdt import FopdtModel
from .pid import PidParams, TwoDofPid
from .plausibility import PlausibilityCheck, PlausibilityParams
from .smith import SmithPredictor


class DutyFeedforward(NamedTuple):
    """What :class:`~peltier_chamber.core.control.preview.PreviewFaceLoop` gives
    :meth:`FaceLoop.step` each sample: the delay-free face the model gives for the feedforward
    now, each branch's feedforward duty (within its range), and the target of the switching
    signal, the face excess over neutral that the trajectory's duty needs (``docs/tracking.md``,
    "The branch with a duty feedforward")."""

    face_nominal_c: float
    duty_heating: float
    duty_cooling: float
    switch_c: float


class Branch(Enum):
    """Active inner controller."""

    HEATING = 'heating'
    COOLING = 'cooling'


# The eight gains of one loop, written once: the LoopTuning field (SI), the paper's name (Tables
# 6 and 8, the tuning JSON), the key in config/controllers.yaml (minutes) and the power of the
# time unit in the gain (T_i, T_d: time; K_b: 1/time).
GAINS = (('kp', 'kp', 'kp', 0), ('ti_s', 'ti', 'ti_min', 1), ('td_s', 'td', 'td_min', 1),
         ('lam', 'lambda', 'lambda', 0), ('mu', 'mu', 'mu', 0), ('eta', 'eta', 'eta', 0),
         ('kb_per_s', 'kb', 'kb_per_min', -1), ('nu', 'nu', 'nu', 0))


@dataclass(frozen=True)
class LoopTuning:
    """One column of Tables 6 / 8 in SI units (the loader converts the paper's minutes).

    ``kb_per_s`` is the back-calculation gain K_b = 1/T_t; ``nu`` the Smith filter ratio.
    """

    kp: float
    ti_s: float
    td_s: float
    lam: float
    mu: float
    eta: float
    kb_per_s: float
    nu: float

    def __post_init__(self) -> None:
        # PidParams validates the PID fields with their names; nu is the predictor's.
        self.pid_params(-1.0, 1.0)
        require(is_finite_number(self.nu) and self.nu > 0,
                'LoopTuning', 'nu', self.nu, 'a finite number > 0')

    @classmethod
    def from_minutes(cls, kp: float, ti_min: float, td_min: float, lam: float, mu: float,
                     eta: float, kb_per_min: float, nu: float) -> 'LoopTuning':
        """Build from the paper's units: T_i, T_d in minutes, K_b in 1/min."""
        return cls.from_unit(60.0, kp, ti_min, td_min, lam, mu, eta, kb_per_min, nu)

    @classmethod
    def from_unit(cls, unit_s: float, *values: float) -> 'LoopTuning':
        """Build from the eight gains in the order of :data:`GAINS`, times in a unit of
        ``unit_s`` seconds (60: the paper's minutes)."""
        return cls(**{field: v * unit_s ** power
                      for (field, _, _, power), v in zip(GAINS, values)})

    def in_unit(self, unit_s: float) -> dict[str, float]:
        """The eight gains with the paper's names (tuning JSON keys), times in a unit of
        ``unit_s`` seconds."""
        return {name: getattr(self, field) / unit_s ** power
                for field, name, _, power in GAINS}

    def pid_params(self, u_min: float, u_max: float) -> PidParams:
        return PidParams(kp=self.kp, ti_s=self.ti_s, td_s=self.td_s, lam=self.lam, mu=self.mu,
                         eta=self.eta, kb_per_s=self.kb_per_s, u_min=u_min, u_max=u_max)


def _positive(owner: str, field: str, value: float) -> None:
    require(isinstance(value, (int, float)) and math.isfinite(value) and value > 0,
            owner, field, value, 'a finite number > 0')


def _plausibility(owner: str, value) -> None:
    require(isinstance(value, PlausibilityParams), owner, 'plausibility', value,
            'a PlausibilityParams (core/control/plausibility.py)')


# The measurement checks' defaults (docs/unattended.md, "Fault catalogue", has the figures):
# * air stuck 300 s: an SHTC3 never repeats that long (runs of 4-6 samples in 24 h); a noise-free
#   source holds its reading from rest for the plant's dead time, up to 190 s in the test suite
#   (a 60-s rest before the step included; the virtual ESP32's 0.01-degC readings: 150-200 s);
# * air rate 2 degC/s: 9x the SHTC3's largest sample-to-sample change (0.21 degC), 16x the
#   fastest door opening the physical plant models (0.12 degC/s with the room 40 K away);
# * face stuck off: the simulated NTC reads its ADC window's edge, one value bit for bit, while
#   the face is above ~70 degC, which the simulated chamber's 165-degC face limit allows (over
#   300 s in test_graph's 8-K heating step, indefinitely for air above ~47 degC at a 20-degC
#   ambient); the firmware returns no reading for a face NTC outside its window (NaN, a fault
#   already) and its interlock keeps the face inside it, so on hardware a face stuck check is
#   sound (the face_loop parameter stuck_after_s);
# * face rate 5 degC/s: 9x the NTC's largest sample-to-sample change (0.57 degC at a -10 degC
#   face), 14x full cooling to full heating on either plant (0.33-0.36 degC/s).
AIR_PLAUSIBILITY = PlausibilityParams(stuck_after_s=300.0, max_rate_c_per_s=2.0)
FACE_PLAUSIBILITY = PlausibilityParams(stuck_after_s=0.0, max_rate_c_per_s=5.0)


@dataclass(frozen=True)
class AirLoopParams:
    """Outer loop C_T: tuning, Smith model G_T (face -> air, Table 5), face limits in degC."""

    tuning: LoopTuning
    model: FopdtModel
    dt_s: float = 1.0
    face_min_c: float = -15.0
    face_max_c: float = 165.0
    max_age_s: float = 5.0
    measurement_filter_s: float = 20.0
    smith_predictor: bool = True     # False: the plain 2-DOF PID (Table 7's comparison)
    plausibility: PlausibilityParams = AIR_PLAUSIBILITY       # of the air reading

    def __post_init__(self) -> None:
        _positive('AirLoopParams', 'dt_s', self.dt_s)
        _plausibility('AirLoopParams', self.plausibility)
        require(isinstance(self.smith_predictor, bool), 'AirLoopParams', 'smith_predictor',
                self.smith_predictor, 'true or false')
        require(math.isfinite(self.measurement_filter_s) and self.measurement_filter_s >= 0,
                'AirLoopParams', 'measurement_filter_s', self.measurement_filter_s,
                'a finite number >= 0 s (0: no filter)')
        _positive('AirLoopParams', 'max_age_s', self.max_age_s)
        require(math.isfinite(self.face_min_c) and math.isfinite(self.face_max_c)
                and self.face_min_c < self.face_max_c, 'AirLoopParams', 'face_min_c',
                (self.face_min_c, self.face_max_c), 'finite and below face_max_c')


@dataclass(frozen=True)
class FaceLoopParams:
    """Inner loops C_Dh / C_Dc, their models G_D (duty -> face, Table 5) and the switch."""

    heating: LoopTuning
    cooling: LoopTuning
    heating_model: FopdtModel
    cooling_model: FopdtModel
    dt_s: float = 1.0
    duty_max: float = 1.0
    hysteresis_c: float = 0.5
    min_dwell_s: float = 300.0
    switch_filter_s: float = 30.0
    neutral_face_c: float = 20.0
    max_age_s: float = 5.0
    smith_predictor: bool = True     # False: the plain 2-DOF PIDs (Table 7's comparison)
    plausibility: PlausibilityParams = FACE_PLAUSIBILITY       # of the face reading

    def __post_init__(self) -> None:
        owner = 'FaceLoopParams'
        _positive(owner, 'dt_s', self.dt_s)
        _plausibility(owner, self.plausibility)
        require(isinstance(self.smith_predictor, bool), owner, 'smith_predictor',
                self.smith_predictor, 'true or false')
        _positive(owner, 'max_age_s', self.max_age_s)
        require(math.isfinite(self.duty_max) and 0 < self.duty_max <= 1, owner, 'duty_max',
                self.duty_max, 'in (0, 1]')
        require(math.isfinite(self.hysteresis_c) and self.hysteresis_c >= 0, owner,
                'hysteresis_c', self.hysteresis_c, 'a finite number >= 0 degC')
        require(math.isfinite(self.min_dwell_s) and self.min_dwell_s >= 0, owner, 'min_dwell_s',
                self.min_dwell_s, 'a finite number >= 0 s')
        require(math.isfinite(self.switch_filter_s) and self.switch_filter_s >= 0, owner,
                'switch_filter_s', self.switch_filter_s, 'a finite number >= 0 s')
        require(math.isfinite(self.neutral_face_c), owner, 'neutral_face_c',
                self.neutral_face_c, 'finite (degC)')
        require(self.heating_model.gain > 0 and self.cooling_model.gain > 0, owner,
                'heating_model.gain', (self.heating_model.gain, self.cooling_model.gain),
                '> 0 for both models (degC of face per unit of signed duty)')


@dataclass(frozen=True)
class CascadeParams:
    air: AirLoopParams
    face: FaceLoopParams
    name: str = ''


@dataclass(frozen=True)
class LoopSnapshot:
    """One sample of a loop, the fields of peltier_chamber_msgs/LoopState."""

    loop: str
    branch: str
    reference: float
    measurement: float
    prediction: float
    p_term: float
    i_term: float
    d_term: float
    output_unclipped: float
    output: float
    saturated: bool
    fault: bool
    fault_reason: str


def _begin_sample(loop, owner: str, t_s: float, dt_s: float) -> None:
    """The start of every loop's sample: time must increase, and a sample more than two sample
    times after the previous one (a gap: the link was lost) re-initialises the loop ("Gaps")."""
    _check_time(owner, loop._t, t_s)
    if _gap(loop._t, t_s, dt_s):
        loop._need_init = True
        loop.resumes += 1
    loop._t = t_s


def _check_time(owner: str, t_prev: float | None, t_s: float) -> None:
    if not math.isfinite(t_s):
        raise ValueError(f'{owner}.step: t_s = {t_s!r} is not finite')
    if t_prev is not None and t_s <= t_prev:
        raise ValueError(f'{owner}.step: t_s = {t_s!r} s does not increase (last sample at '
                         f'{t_prev!r} s); dt must be > 0')


def _gap(t_prev: float | None, t_s: float, dt_s: float) -> bool:
    """Samples were missed (see "Gaps" above)."""
    return t_prev is not None and t_s - t_prev > 2.0 * dt_s


def _bad_input(name: str, value: float, t_s: float, stamp_s: float | None,
               max_age_s: float) -> str:
    """Empty string when the input is usable, else the reason. A batch (arrays) does not
    simulate sensor faults: a non-finite value there is an error."""
    if not all_finite(value):
        if is_batch(value):
            bad = np.flatnonzero(~np.isfinite(value))
            raise ValueError(f'{name} is not finite in scenario(s) {bad[:5].tolist()} at '
                             f't = {t_s} s: a batch does not simulate sensor faults (run that '
                             'scenario alone)')
        return f'{name} is not finite ({value!r})'
    if stamp_s is not None and t_s - stamp_s > max_age_s:
        return f'{name} is stale ({t_s - stamp_s:.3f} s old > {max_age_s} s)'
    return ''


def _bad_measurement(check: PlausibilityCheck, value: float, t_s: float,
                     stamp_s: float | None, max_age_s: float) -> str:
    """:func:`_bad_input` of the loop's measurement, then the plausibility of a usable reading
    (stuck, rate: ``core/control/plausibility.py``). The loops call it only when the reference
    of the sample is usable: a sample whose reference is bad is a fault anyway, and the preview
    air loop hands its air loop the raw air (not air minus the nominal air) on exactly those
    samples, which must not enter the check's history."""
    return (_bad_input(check.name, value, t_s, stamp_s, max_age_s)
            or check.check(t_s, value))


class AirLoop:
    """Outer loop C_T: air temperature -> face reference (degC)."""

    def __init__(self, params: AirLoopParams) -> None:
        self._params = params
        self._pid = TwoDofPid(params.tuning.pid_params(params.face_min_c, params.face_max_c))
        self._smith = SmithPredictor(params.model, params.tuning.nu, params.dt_s)
        self._t = None
        self._need_init = True
        self.resumes = 0
        self._output = math.nan
        self._fault = ''
        tf = params.measurement_filter_s
        self._filter_keep = math.exp(-params.dt_s / tf) if tf > 0 else 0.0
        self._air_filtered = math.nan
        self._air_raw = math.nan
        self.plausibility = PlausibilityCheck(params.plausibility, 'air temperature')

    @property
    def params(self) -> AirLoopParams:
        return self._params

    @property
    def fault(self) -> str:
        """Reason of this sample's fault, empty when the sample was valid."""
        return self._fault

    @property
    def output(self) -> float:
        return self._output

    def retune(self, tuning: LoopTuning) -> None:
        """New gains without a bump; invalid tunings raise before anything changes."""
        p = self._params
        new_pid = tuning.pid_params(p.face_min_c, p.face_max_c)
        self._pid.retune(new_pid)
        if tuning.nu != self._smith.nu:
            self._smith.set_model(p.model, tuning.nu)
        self._params = replace(p, tuning=tuning)

    def step(self, t_s: float, reference_c: float, air_c: float, *, face_c: float = math.nan,
             inner_saturated: bool = False, air_stamp_s: float | None = None,
             measured_c: float | None = None) -> float:
        """Face reference for this sample; NaN with :attr:`fault` set when the sample is bad.
        ``measured_c``: the air as the sensor read it, when ``air_c`` is relative to a nominal
        trajectory (the preview air loop): the plausibility checks judge the reading itself."""
        p = self._params
        _begin_sample(self, 'AirLoop', t_s, p.dt_s)
        raw = air_c if measured_c is None else measured_c
        reason = (_bad_input('reference', reference_c, t_s, None, p.max_age_s)
                  or _bad_measurement(self.plausibility, raw, t_s, air_stamp_s, p.max_age_s)
                  or _bad_input('air temperature', air_c, t_s, air_stamp_s, p.max_age_s))
        face_ok = all_finite(face_c)
        if reason:
            self._fault = reason
            self._need_init = True
            self._output = math.nan
            return math.nan
        self._fault = ''
        if self._need_init:
            start = clip(face_c if face_ok else air_c, p.face_min_c, p.face_max_c)
            self._smith.reset(start, air_c)
            self._pid.reset(start, reference_c, air_c)
            self._air_filtered = air_c
            self._need_init = False
        self._air_raw = air_c
        keep = self._filter_keep
        self._air_filtered = keep * self._air_filtered + (1.0 - keep) * air_c
        y_hat = self._smith.predict(self._air_filtered)
        if not p.smith_predictor:
            y_hat = self._air_filtered    # the model still runs: switching it on is bumpless
        u = self._pid.update(reference_c, y_hat, p.dt_s)
        applied = u
        if face_ok and inner_saturated is not False:
            # a saturated inner loop: what is applied is the face the inner loop can reach
            applied = where(inner_saturated, clip(face_c, p.face_min_c, p.face_max_c), u)
            self._pid.set_applied(applied)
        self._smith.advance(applied)
        self._output = u
        return u

    @property
    def state(self) -> LoopSnapshot:
        t = self._pid.terms
        return LoopSnapshot('C_T', '', t.reference, self._air_raw, self._smith.prediction,
                            t.p, t.i, t.d, t.unclipped, t.output, t.output != t.unclipped,
                            bool(self._fault), self._fault)


class FaceLoop:
    """Inner loops C_Dh / C_Dc: face reference -> signed duty, with the branch switch."""

    def __init__(self, params: FaceLoopParams) -> None:
        self._params = params
        dm = params.duty_max
        self._pids = {Branch.HEATING: TwoDofPid(params.heating.pid_params(0.0, dm)),
                      Branch.COOLING: TwoDofPid(params.cooling.pid_params(-dm, 0.0))}
        longest = max(params.heating_model.dead_time_s, params.cooling_model.dead_time_s)
        self._heating = True         # the active branch: a bool, or one per scenario (batch)
        self._smith = SmithPredictor(params.heating_model, params.heating.nu, params.dt_s,
                                     max_dead_time_s=longest)
        self._neutral_c = params.neutral_face_c
        self._signal = 0.0
        self._t = None
        self._t_switch = -math.inf
        self._need_init = True
        self.resumes = 0
        self._duty = 0.0
        self._fault = ''
        self._switches = 0
        self._ff_total = 0.0         # with a duty feedforward: last feedforward + feedback, unclipped
        self._ff_mode = False        # the last sample ran with a duty feedforward
        self._ff_saturated = False
        self.plausibility = PlausibilityCheck(params.plausibility, 'face temperature')

    @property
    def params(self) -> FaceLoopParams:
        return self._params

    @property
    def branch(self) -> Branch:
        if is_batch(self._heating):
            raise TypeError('FaceLoop.branch: a batch has one branch per scenario (heating)')
        return Branch.HEATING if self._heating else Branch.COOLING

    @property
    def heating(self):
        """True where the heating branch is active (a bool, or an array for a batch)."""
        return self._heating

    @property
    def switch_count(self) -> int:
        return self._switches

    @property
    def fault(self) -> str:
        return self._fault

    @property
    def duty(self) -> float:
        return self._duty

    @property
    def saturated(self) -> bool:
        """True when the active controller's output is clipped (face cannot follow its ref)."""
        if self._fault:
            return False
        if self._ff_mode:            # the clip of feedforward + law (exact, not applied - ff)
            return self._ff_saturated
        h, c = self._pids[Branch.HEATING], self._pids[Branch.COOLING]
        return where(self._heating, h.applied != h.unclipped, c.applied != c.unclipped)

    def set_neutral(self, neutral_face_c: float) -> None:
        """Update the zero-duty face temperature (the ambient), e.g. from an ambient sensor."""
        if all_finite(neutral_face_c):     # one value, or one per scenario (batch)
            self._neutral_c = neutral_face_c

    def _model(self, branch: Branch) -> tuple[FopdtModel, float]:
        p = self._params
        if branch is Branch.HEATING:
            return p.heating_model, p.heating.nu
        return p.cooling_model, p.cooling.nu

    def retune(self, heating: LoopTuning | None = None, cooling: LoopTuning | None = None) -> None:
        """New inner gains without a bump; invalid tunings raise before anything changes."""
        p = self._params
        heating = heating or p.heating
        cooling = cooling or p.cooling
        new_h = heating.pid_params(0.0, p.duty_max)
        new_c = cooling.pid_params(-p.duty_max, 0.0)
        self._pids[Branch.HEATING].retune(new_h)
        self._pids[Branch.COOLING].retune(new_c)
        self._params = replace(p, heating=heating, cooling=cooling)
        model, nu = self._model(self.branch)
        if nu != self._smith.nu:
            self._smith.set_model(model, nu)

    def _switching(self, t_s: float, active_unclipped):
        """Where the branch changes at this sample (conditions 1-3 of the module docstring)."""
        p = self._params
        half = 0.5 * p.hysteresis_c
        heating = self._heating
        to_cooling = heating & (self._signal < -half) & (active_unclipped <= 0.0)
        to_heating = (heating ^ True) & (self._signal > half) & (active_unclipped >= 0.0)
        return (t_s - self._t_switch >= p.min_dwell_s) & (to_cooling | to_heating)

    def _switch(self, heating, changed) -> None:
        """Make ``heating`` the active branches; the Smith model follows where ``changed``."""
        self._heating = heating
        if not is_batch(changed):
            if changed:
                self._smith.set_model(*self._model(Branch.HEATING if heating else
                                                   Branch.COOLING))
            return
        for branch, mask in ((Branch.HEATING, changed & heating),
                             (Branch.COOLING, changed & (heating ^ True))):
            if mask.any():
                self._smith.set_model(*self._model(branch), where_=mask)

    def _initialise(self, target, face_ref_c, face_c) -> None:
        """(Re-)start from zero duty: the branch of the target's sign, both laws and the Smith
        predictor reset to the measured face (bumpless after a fault, a gap or at start)."""
        self._signal = target
        self._t_switch = -math.inf  # the first change after (re-)initialisation is free
        heating = target >= 0
        self._switch(heating, heating != self._heating)
        self._smith.reset(0.0, face_c)
        for pid in self._pids.values():
            pid.reset(0.0, face_ref_c, face_c)
        self._need_init = False

    def _update_branch(self, t_s: float, target, active_unclipped=None) -> None:
        """Filter the switching signal and change branch where conditions 1-3 hold."""
        p = self._params
        h = p.dt_s
        alpha = h / (p.switch_filter_s + h)  # backward Euler low-pass of the switch signal
        self._signal = self._signal + alpha * (target - self._signal)
        pid_h, pid_c = self._pids[Branch.HEATING], self._pids[Branch.COOLING]
        if active_unclipped is None:
            active_unclipped = where(self._heating, pid_h.unclipped, pid_c.unclipped)
        changed = self._switching(t_s, active_unclipped)
        if any_true(changed):
            self._t_switch = where(changed, t_s, self._t_switch)
            self._switches = self._switches + changed
            self._switch(self._heating ^ changed, changed)

    def step(self, t_s: float, face_ref_c: float, face_c: float, *,
             face_stamp_s: float | None = None, ref_stamp_s: float | None = None,
             feedforward: DutyFeedforward | None = None) -> float:
        """Signed duty in [-duty_max, duty_max] for this sample (0 on a fault): the input
        check, the branch (initialise or switch), then the active law through the Smith
        predictor; the same code for one scenario and for a batch (arrays).

        ``feedforward`` (a :class:`DutyFeedforward`, one scenario only; see
        :class:`~peltier_chamber.core.control.preview.PreviewFaceLoop`): the duty of each
        branch's feedforward (within that branch's duty range), the delay-free face the
        model gives for it now, and the switching signal's target. The active law then runs
        around that nominal trajectory (its reference and Smith prediction relative to
        ``face_nominal_c``) and its output is added to the branch's feedforward duty; the clip
        and the back-calculation act on the sum; the switching signal filters ``switch_c``
        instead of ``face_ref - neutral``. ``None``: the paper's face loop, bit for bit."""
        if feedforward is not None:
            return self._step_ff(t_s, face_ref_c, face_c, face_stamp_s, ref_stamp_s,
                                 feedforward)
        self._ff_mode = False
        p = self._params
        _begin_sample(self, 'FaceLoop', t_s, p.dt_s)
        reason = (_bad_input('face reference', face_ref_c, t_s, ref_stamp_s, p.max_age_s)
                  or _bad_measurement(self.plausibility, face_c, t_s, face_stamp_s,
                                      p.max_age_s))
        if reason:
            return self._zero_on_fault(reason)
        self._fault = ''
        h = p.dt_s
        target = face_ref_c - self._neutral_c
        if self._need_init:
            self._initialise(target, face_ref_c, face_c)
        else:
            self._update_branch(t_s, target)
        pid_h, pid_c = self._pids[Branch.HEATING], self._pids[Branch.COOLING]
        y_hat = self._smith.predict(face_c)
        if not p.smith_predictor:
            y_hat = face_c
        heating = self._heating
        # both laws advance and the inactive one is then reset to track the applied duty
        # (bumpless at the next switch); the reset sets every state the update touched, so
        # this is the active law alone, per scenario
        duty = where(heating, pid_h.update(face_ref_c, y_hat, h),
                     pid_c.update(face_ref_c, y_hat, h))
        pid_h.reset(duty, face_ref_c, y_hat, where_=heating ^ True)
        pid_c.reset(duty, face_ref_c, y_hat, where_=heating)
        self._smith.advance(duty)
        self._duty = duty
        return duty

    def _zero_on_fault(self, reason: str) -> float:
        """A bad sample: zero duty and the fault flag; the Smith model records the zero that
        was applied and the loop re-initialises bumplessly when valid data returns."""
        self._fault = reason
        self._need_init = True
        self._duty = 0.0
        self._smith.advance(0.0)
        return 0.0

    def _step_ff(self, t_s, face_ref_c, face_c, face_stamp_s, ref_stamp_s, feedforward):
        """:meth:`step` with a duty feedforward (one scenario)."""
        p = self._params
        _begin_sample(self, 'FaceLoop', t_s, p.dt_s)
        self._ff_mode = True
        self._ff_saturated = False
        f_nom, d_heat, d_cool, switch_c = feedforward
        reason = (_bad_input('face reference', face_ref_c, t_s, ref_stamp_s, p.max_age_s)
                  or _bad_measurement(self.plausibility, face_c, t_s, face_stamp_s,
                                      p.max_age_s)
                  or _bad_input('face feedforward', f_nom + d_heat + d_cool + switch_c, t_s,
                                None, p.max_age_s))
        if reason:
            self._ff_total = 0.0
            return self._zero_on_fault(reason)
        self._fault = ''
        target = switch_c          # the sign of the duty the trajectory needs, not of the face's
        started = self._need_init
        if started:
            self._initialise(target, face_ref_c, face_c)
        else:
            self._update_branch(t_s, target, self._ff_total)
        heating = self._heating
        y_hat = self._smith.predict(face_c)
        if not p.smith_predictor:
            y_hat = face_c
        r_dev, y_dev = face_ref_c - f_nom, y_hat - f_nom
        active = self._pids[Branch.HEATING if heating else Branch.COOLING]
        inactive = self._pids[Branch.COOLING if heating else Branch.HEATING]
        d_ff, d_other = (d_heat, d_cool) if heating else (d_cool, d_heat)
        if started:
            # restart on the nominal trajectory: no feedback correction pending
            active.reset(0.0, r_dev, y_dev)
        active.update(r_dev, y_dev, p.dt_s)
        total = d_ff + active.unclipped
        lo, hi = (0.0, p.duty_max) if heating else (-p.duty_max, 0.0)
        duty = min(max(total, lo), hi)
        active.set_applied(duty - d_ff)      # back-calculation on the sum
        self._ff_saturated = duty != total
        inactive.reset(duty - d_other, r_dev, y_dev)
        self._ff_total = total
        self._smith.advance(duty)
        self._duty = duty
        return duty

    def pid(self, branch: Branch) -> TwoDofPid:
        """The controller of one branch (read-only use: introspection and tests)."""
        return self._pids[branch]

    @property
    def state(self) -> LoopSnapshot:
        branch = self.branch
        t = self._pids[branch].terms
        name = 'C_Dh' if branch is Branch.HEATING else 'C_Dc'
        if self._ff_mode:            # the law runs around the feedforward: report the sum
            return LoopSnapshot(name, branch.value, t.reference, self._smith.measurement,
                                self._smith.prediction, t.p, t.i, t.d, self._ff_total,
                                self._duty, self._ff_saturated and not self._fault,
                                bool(self._fault), self._fault)
        return LoopSnapshot(name, branch.value, t.reference, self._smith.measurement,
                            self._smith.prediction, t.p, t.i, t.d, t.unclipped, self._duty,
                            t.output != t.unclipped, bool(self._fault), self._fault)


class CascadeController:
    """Outer and inner loop composed, one :meth:`step` per sample (the offline engine's view).

    With ``preview`` (:class:`~peltier_chamber.core.control.preview.PreviewParams`) the outer
    loop is the :class:`~peltier_chamber.core.control.preview.PreviewAirLoop`: the feedforward
    from the reference ahead (``step(..., reference_ahead=...)``, ``docs/tracking.md``) with
    the same :class:`AirLoop` around it, and, with ``preview.duty_feedforward``, the
    :class:`~peltier_chamber.core.control.preview.PreviewFaceLoop` (the inverse of the face
    model along the same trajectory, the same :class:`FaceLoop` around it); without it, the
    paper's pure cascade."""

    def __init__(self, params: CascadeParams, preview=None) -> None:
        self.params = params
        self.air = AirLoop(params.air)
        self.face = FaceLoop(params.face)
        self.outer = None
        self.inner = None
        if preview is not None:
            from .preview import PreviewAirLoop, PreviewFaceLoop, PreviewFeedforward
            self.outer = PreviewAirLoop(self.air, PreviewFeedforward(
                preview, params.face.neutral_face_c))
            if preview.duty_feedforward:
                self.inner = PreviewFaceLoop(self.face, PreviewFeedforward(
                    preview, params.face.neutral_face_c))
        # the face loop reuses the air loop's recoverable reference where both pad the
        # reference ahead to the same length (always with the default settings; decided once,
        # so the face loop's own is either always or never used)
        self._share_recovered = (self.inner is not None and self.inner.preview.params
                                 .horizon_samples == self.outer.preview.params.horizon_samples)

    def set_ambient(self, ambient_c: float) -> None:
        self.face.set_neutral(ambient_c)
        if self.outer is not None:
            self.outer.set_ambient(ambient_c)
        if self.inner is not None:
            self.inner.set_ambient(ambient_c)

    def step(self, t_s: float, reference_c: float, air_c: float, face_c: float, *,
             air_stamp_s: float | None = None, face_stamp_s: float | None = None,
             reference_ahead=None) -> float:
        """Signed duty for this sample; zero when any input is bad (see :attr:`fault`).
        ``reference_ahead``: the reference from this sample on at the sample time (with a
        preview; ``reference_c`` is then its first value)."""
        if self.outer is None:
            face_ref = self.air.step(t_s, reference_c, air_c, face_c=face_c,
                                     inner_saturated=self.face.saturated,
                                     air_stamp_s=air_stamp_s)
        else:
            face_ref = self.outer.step(t_s, reference_ahead, air_c, face_c=face_c,
                                       inner_saturated=self.face.saturated,
                                       air_stamp_s=air_stamp_s, reference_c=reference_c)
        if self.inner is not None:
            return self.inner.step(t_s, reference_ahead, face_ref, face_c,
                                   face_stamp_s=face_stamp_s,
                                   recovered_ahead=(self.outer.recovered
                                                    if self._share_recovered else None))
        return self.face.step(t_s, face_ref, face_c, face_stamp_s=face_stamp_s)

    @property
    def fault(self) -> str:
        if self.inner is not None:
            return self.outer.fault or self.inner.fault
        if self.outer is not None:
            return self.outer.fault or self.face.fault
        return self.air.fault or self.face.fault

    @property
    def face_reference_c(self) -> float:
        return self.air.output if self.outer is None else self.outer.output
