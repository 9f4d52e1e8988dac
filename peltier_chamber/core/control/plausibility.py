"""Plausibility of a loop's measurement: a stuck sensor and a reading that jumps
(``docs/controller.md``, "Bad numbers"; ``docs/unattended.md``, "Fault catalogue").

:class:`AirLoop` and :class:`FaceLoop` (``core/control/cascade.py``) run one
:class:`PlausibilityCheck` on their measurement (the air, the face temperature) after the
finite / fresh check; a reason it gives is a fault sample like a NaN reading: zero output, the
fault flag with the reason, nothing of the law updated, a bumpless restart at the next good
sample. The ROS loops and the offline engine hold the same loops, so they share it.

* **Stuck**: a reading exactly equal (``==``: bit-identical for a finite float) to every reading
  since the first of its run, for longer than ``stuck_after_s`` (``t - t_first > stuck_after_s``),
  is stuck: each such sample is a fault until the reading changes; the first different reading
  starts a new run and is good. A noisy sensor never repeats that long: the SHTC3 (0.1 degC
  repeatability, 3 sigma, 0.01 degC steps) repeats a reading on about 8 % of consecutive
  samples, the face NTC through the 12-bit ADC on a few percent; the longest runs in 24-h trials
  are 4-6 samples. A noise-free or coarsely quantised source (a simulated ideal sensor, the
  virtual ESP32 device) does repeat: at rest, for the plant's dead time, at an exact equilibrium,
  and a face NTC beyond its ADC window reads the window edge. The loops' defaults and the
  figures behind them: ``cascade.AIR_PLAUSIBILITY`` / ``FACE_PLAUSIBILITY`` and
  ``docs/unattended.md``.
* **Rate**: a reading more than ``max_rate_c_per_s * (t - t_valid)`` from the last *valid*
  reading (the last one this check passed, at ``t_valid``) is implausible: that sample is a
  fault, and the next reading is compared with the same valid one, so a single spike costs one
  sample and a true step larger than the rate is accepted once the allowance has grown to it
  (no lock-out). Readings this check refused (a spike, a stuck sample) never become the
  valid one.

``0`` disables either check. A batch of scenarios (numpy arrays) is not checked: a batch does
not simulate sensor faults (a non-finite value there is an error, ``cascade._bad_input``) and
has no per-scenario fault path, so the check would be a per-scenario zero-duty it cannot give;
a batch equals its single runs as long as no single run trips a check.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..arrays import is_batch
from ..errors import is_finite_number, require


@dataclass(frozen=True)
class PlausibilityParams:
    """Thresholds of one measurement's plausibility check; 0 disables a check."""

    stuck_after_s: float = 300.0
    max_rate_c_per_s: float = 2.0

    def __post_init__(self) -> None:
        owner = 'PlausibilityParams'
        require(is_finite_number(self.stuck_after_s) and self.stuck_after_s >= 0, owner,
                'stuck_after_s', self.stuck_after_s, 'a finite number >= 0 s (0: no check)')
        require(is_finite_number(self.max_rate_c_per_s) and self.max_rate_c_per_s >= 0, owner,
                'max_rate_c_per_s', self.max_rate_c_per_s,
                'a finite number >= 0 degC/s (0: no check)')


class PlausibilityCheck:
    """The stateful check of one measurement (``name`` goes into the reason).

    >>> c = PlausibilityCheck(PlausibilityParams(stuck_after_s=2.0, max_rate_c_per_s=1.0),
    ...                       'air temperature')
    >>> c.check(0.0, 5.0), c.check(1.0, 5.5)
    ('', '')
    >>> c.check(2.0, 9.0)        # 3.5 degC in 1 s  # doctest: +ELLIPSIS
    'air temperature implausible: 9.0 is +3.5 degC from the last valid reading 5.5 1 s before...'
    >>> c.check(3.0, 6.0), c.check(4.0, 6.0), c.check(5.0, 6.0)    # 0.5 degC in 2 s: valid
    ('', '', '')
    >>> c.check(6.0, 6.0)
    'air temperature stuck: the same reading 6.0 for 3 s (> stuck_after_s = 2 s)'
    """

    def __init__(self, params: PlausibilityParams, name: str) -> None:
        self.params = params
        self.name = name
        self._run_value = math.nan     # the reading of the current run of identical readings
        self._run_start_s = math.nan   # the time of its first reading
        self._valid = math.nan         # the last reading this check passed, and its time
        self._valid_s = math.nan
        self.stuck_samples = 0         # counters, for diagnostics and tests
        self.rate_samples = 0

    def check(self, t_s: float, value) -> str:
        """'' when the finite reading ``value`` at ``t_s`` is plausible, else the reason.
        Arrays (a batch) are not checked (module docstring)."""
        if is_batch(value):
            return ''
        p = self.params
        if value == self._run_value:
            held = t_s - self._run_start_s
            if p.stuck_after_s > 0 and held > p.stuck_after_s:
                self.stuck_samples += 1
                return (f'{self.name} stuck: the same reading {value!r} for {held:.6g} s '
                        f'(> stuck_after_s = {p.stuck_after_s:g} s)')
        else:
            self._run_value = value
            self._run_start_s = t_s
        if p.max_rate_c_per_s > 0 and self._valid == self._valid:     # a valid one seen
            dt = t_s - self._valid_s
            jump = value - self._valid
            if abs(jump) > p.max_rate_c_per_s * dt:
                self.rate_samples += 1
                return (f'{self.name} implausible: {value!r} is {jump:+.4g} degC from the last '
                        f'valid reading {self._valid!r} {dt:.6g} s before (> max_rate_c_per_s '
                        f'= {p.max_rate_c_per_s:g} degC/s): sample rejected')
        self._valid = value
        self._valid_s = t_s
        return ''
