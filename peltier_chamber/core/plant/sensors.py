"""Measurement models of the chamber's sensors; every random source has its own seed.

* :class:`SensorParams`: a digital sensor: per-sensor calibration offset drawn once from
  ``accuracy_c`` (uniform), Gaussian repeatability noise and the output resolution. The chamber
  air is an SHTC3 (+-0.2 degC typical accuracy, 0.1 degC repeatability, 0.01 degC resolution).
  Sensirion states repeatability as 3 times the standard deviation (3 sigma) of consecutive
  readings at constant conditions, a measure of the noise on the sensor output (the footnote of
  its SHT3x / SHT4x data sheets and of the SHTC3's Table 2), so the noise is 0.1 / 3 degC 1 sigma;
  see ``docs/models.md``.
* :class:`NtcAdcParams`: the module-face NTC (10 k, beta 3950) at the top of a divider to
  3.3 V with a fixed resistor to ground, read by the ESP32's 12-bit ADC (11 dB attenuation) with
  multisampling. The ADC is only usable between ~0.15 and ~2.45 V: outside that window the
  reading sticks at the window edge, so with the 5.1 k resistor faces colder than about -20 degC
  or hotter than about 70 degC read as the limit, and one ADC step is worth more degrees the
  further the face is from the middle of the window (accuracy degrades at hot faces).
* :class:`Ds18b20Params`: the DS18B20 air probes: 0.0625 degC steps (12 bit), a 750 ms
  conversion (the value read at a sample was converted from the temperature one sample
  earlier), a per-sensor offset within the +-0.5 degC accuracy.

The physical sensor lags and transport delays live in the plant (what the sensor body sees);
these models add the electrical side.

A sequence of seeds makes a sensor of a batch of scenarios: each scenario draws from its own
generator exactly what a single sensor with that seed draws, so scenario b of a batch reads what
a single run with seed b reads.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..arrays import clip, exp, finite, log, round_to, where
from ..errors import require


def _check(owner, obj, names, lo=0.0, strict=False):
    for name in names:
        v = getattr(obj, name)
        ok = isinstance(v, (int, float)) and math.isfinite(v) and (v > lo if strict else v >= lo)
        require(ok, owner, name, v, f'a finite number {">" if strict else ">="} {lo}')


@dataclass(frozen=True)
class SensorParams:
    noise_sd_c: float = 0.0
    resolution_c: float = 0.0
    offset_c: float = 0.0
    accuracy_c: float = 0.0      # per-sensor offset drawn uniformly in [-accuracy, accuracy]

    def __post_init__(self) -> None:
        _check('SensorParams', self, ('noise_sd_c', 'resolution_c', 'accuracy_c'))
        require(math.isfinite(self.offset_c), 'SensorParams', 'offset_c', self.offset_c, 'finite')


@dataclass(frozen=True)
class NtcAdcParams:
    r25_ohm: float = 10_000.0
    beta_k: float = 3950.0
    r_fixed_ohm: float = 5_100.0
    v_ref_v: float = 3.3
    adc_bits: int = 12
    v_min_v: float = 0.15        # ESP32 ADC, 11 dB: usable window
    v_max_v: float = 2.45
    noise_lsb: float = 6.0       # per conversion (the ESP32 ADC is noisy)
    multisample: int = 16        # conversions averaged per reading
    r25_tolerance: float = 0.01  # this NTC's R25 is off by up to +-1 % (~+-0.25 degC), seeded

    def __post_init__(self) -> None:
        _check('NtcAdcParams', self, ('r25_ohm', 'beta_k', 'r_fixed_ohm', 'v_ref_v'), strict=True)
        _check('NtcAdcParams', self, ('noise_lsb', 'r25_tolerance'))
        require(0 < self.v_min_v < self.v_max_v < self.v_ref_v, 'NtcAdcParams', 'v_min_v',
                (self.v_min_v, self.v_max_v), '0 < v_min_v < v_max_v < v_ref_v')
        require(isinstance(self.adc_bits, int) and 8 <= self.adc_bits <= 16, 'NtcAdcParams',
                'adc_bits', self.adc_bits, 'an integer in [8, 16]')
        require(isinstance(self.multisample, int) and self.multisample >= 1, 'NtcAdcParams',
                'multisample', self.multisample, 'an integer >= 1')

    @property
    def full_scale(self) -> int:
        return (1 << self.adc_bits) - 1

    def volts(self, t_c: float, r25_ohm: float | None = None) -> float:
        r25 = self.r25_ohm if r25_ohm is None else r25_ohm
        r = r25 * exp(self.beta_k * (1.0 / (t_c + 273.15) - 1.0 / 298.15))
        return self.v_ref_v * self.r_fixed_ohm / (self.r_fixed_ohm + r)

    def temperature(self, v: float) -> float:
        """Inverse of :meth:`volts` (the firmware's beta conversion)."""
        r = self.r_fixed_ohm * (self.v_ref_v / v - 1.0)
        return 1.0 / (1.0 / 298.15 + log(r / self.r25_ohm) / self.beta_k) - 273.15

    def code_to_c(self, code: float) -> float:
        v = clip(code / self.full_scale * self.v_ref_v, self.v_min_v, self.v_max_v)
        return self.temperature(v)


@dataclass(frozen=True)
class Ds18b20Params:
    resolution_c: float = 0.0625
    accuracy_c: float = 0.5

    def __post_init__(self) -> None:
        _check('Ds18b20Params', self, ('resolution_c', 'accuracy_c'))


SHTC3_REPEATABILITY_C = 0.1     # data sheet, 3 sigma of consecutive readings
AIR_SHTC3 = SensorParams(noise_sd_c=SHTC3_REPEATABILITY_C / 3.0, resolution_c=0.01, accuracy_c=0.2)
FACE_NTC = NtcAdcParams()
AIR_DS18B20 = Ds18b20Params()


class _Streams:
    """One seeded generator per scenario: a single seed, or a sequence of them (a batch)."""

    def __init__(self, seed) -> None:
        self.batch = not isinstance(seed, (int, np.integer))
        self.rngs = [np.random.default_rng(s) for s in (seed if self.batch else (seed,))]

    def uniform(self):
        v = [g.uniform(-1, 1) for g in self.rngs]
        return np.array(v) if self.batch else v[0]

    def normal_block(self, n: int) -> np.ndarray:
        """n draws per scenario: shape (n,), or (n, B) for a batch."""
        if self.batch:
            return np.stack([g.standard_normal(n) for g in self.rngs], axis=1)
        return self.rngs[0].standard_normal(n)


class Sensor:
    """A digital sensor: ``measure(true_c)`` gives the reading."""

    def __init__(self, params: SensorParams, seed) -> None:
        self.params = params
        self._streams = _Streams(seed)
        self._offset = params.offset_c + (self._streams.uniform() * params.accuracy_c
                                          if params.accuracy_c else 0.0)
        self._block = np.empty(0)     # noise drawn in blocks: one Python call per sample
        self._i = 0

    def _noise(self):
        if self._i >= len(self._block):
            self._block = self._streams.normal_block(4096)
            self._i = 0
        self._i += 1
        row = self._block[self._i - 1]
        return row if self._streams.batch else float(row)

    def measure(self, true_c: float) -> float:
        p = self.params
        y = true_c + self._offset
        if p.noise_sd_c:
            y = y + p.noise_sd_c * self._noise()
        if p.resolution_c:
            y = round_to(y, p.resolution_c)
        return y


class NtcAdcSensor(Sensor):
    """NTC + divider + 12-bit ADC with multisampling and the ADC's usable window."""

    def __init__(self, params: NtcAdcParams, seed) -> None:
        self.params = params
        self._streams = _Streams(seed)
        self._block = np.empty(0)
        self._i = 0
        self._sd = params.noise_lsb / math.sqrt(params.multisample)
        # this part's actual R25; the firmware converts with the nominal one
        self._r25 = params.r25_ohm * (1.0 + params.r25_tolerance * self._streams.uniform())

    def measure(self, true_c: float) -> float:
        p = self.params
        if isinstance(true_c, float) and not math.isfinite(true_c):
            return math.nan
        v = clip(p.volts(true_c, self._r25), 0.0, p.v_ref_v)
        code = v / p.v_ref_v * p.full_scale + self._sd * self._noise()
        # the average of integer conversions, kept to 1/multisample of a code
        code = round_to(clip(code, 0.0, float(p.full_scale)) * p.multisample, 1.0) / p.multisample
        return p.code_to_c(code)


class Ds18b20Sensor(Sensor):
    """12-bit DS18B20: the reading of a sample was converted one sample earlier."""

    def __init__(self, params: Ds18b20Params, seed) -> None:
        self.params = params
        self._streams = _Streams(seed)
        self._offset = self._streams.uniform() * params.accuracy_c
        self._last = math.nan

    def measure(self, true_c: float) -> float:
        p = self.params
        reading = where(finite(self._last), self._last, true_c)
        self._last = true_c                       # converting now, read at the next sample
        return round_to(reading + self._offset, p.resolution_c)


def make_sensor(params, seed: int) -> Sensor:
    if isinstance(params, NtcAdcParams):
        return NtcAdcSensor(params, seed)
    if isinstance(params, Ds18b20Params):
        return Ds18b20Sensor(params, seed)
    return Sensor(params, seed)
