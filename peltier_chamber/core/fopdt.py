"""First-order-plus-dead-time model G(s) = kappa e^(-theta s)/(T s + 1) (eqs 19-20, Table 5).

Shared by the Smith predictor, the tuning rules, identification and the identified plant.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import is_finite_number, require


@dataclass(frozen=True)
class FopdtModel:
    """kappa e^(-theta s)/(T s + 1), times in seconds.

    Parameters
    ----------
    gain : float
        Static gain kappa (output units per input unit), finite and non-zero.
    tau_s : float
        Time constant T in seconds, > 0.
    dead_time_s : float
        Dead time theta in seconds, > 0.

    Examples
    --------
    Table 5's face -> air model, given in minutes:

    >>> FopdtModel.from_minutes(0.5441, 26.85, 1.17).tau_s
    1611.0
    >>> FopdtModel(gain=0.0, tau_s=1.0, dead_time_s=1.0)
    Traceback (most recent call last):
    ...
    peltier_chamber.core.errors.ConfigError: FopdtModel.gain = 0.0: must be finite and non-zero
    """

    gain: float
    tau_s: float
    dead_time_s: float

    def __post_init__(self) -> None:
        require(is_finite_number(self.gain) and self.gain != 0, 'FopdtModel', 'gain', self.gain,
                'finite and non-zero')
        require(is_finite_number(self.tau_s) and self.tau_s > 0, 'FopdtModel', 'tau_s', self.tau_s,
                'a finite time constant > 0 s')
        require(is_finite_number(self.dead_time_s) and self.dead_time_s > 0, 'FopdtModel', 'dead_time_s',
                self.dead_time_s, 'a finite dead time > 0 s')

    @classmethod
    def from_minutes(cls, gain: float, tau_min: float, dead_time_min: float) -> 'FopdtModel':
        """Build from the paper's minutes (Table 5)."""
        return cls(gain=gain, tau_s=tau_min * 60.0, dead_time_s=dead_time_min * 60.0)

    @property
    def tau_min(self) -> float:
        return self.tau_s / 60.0

    @property
    def dead_time_min(self) -> float:
        return self.dead_time_s / 60.0

    def step_response(self, t_s, amplitude: float = 1.0):
        """Response to a step of ``amplitude`` at t = 0 (numpy array in, array out)."""
        import numpy as np
        t = np.asarray(t_s, dtype=float) - self.dead_time_s
        return np.where(t > 0, self.gain * amplitude * (1.0 - np.exp(-np.maximum(t, 0) / self.tau_s)), 0.0)

def zoh_coefficients(gain: float, tau_s: float, dead_time_s: float, dt_s: float
                     ) -> tuple[float, int, float, float]:
    """The exact zero-order-hold discretisation of kappa e^(-theta s)/(T s + 1) at the sample
    time h, with a fractional dead time theta = (m + f) h, 0 <= f < 1 (modified z-transform)::

        x_(k+1) = a x_k + b0 u_(k-m) + b1 u_(k-m-1),  a = e^(-h/T), a1 = e^(-(1-f) h/T),
        b0 = kappa (1 - a1), b1 = kappa (a1 - a)

    Returns (a, m, b0, b1); an integer delay (f = 0) gives b1 = 0, the pure shift. The Smith
    predictor (eq. 22), the identification's simulation-error fit and the planner use it.

    >>> a, m, b0, b1 = zoh_coefficients(2.0, 10.0, 2.5, 1.0)
    >>> m, round(a, 6), round(b0 + b1, 6) == round(2.0 * (1 - a), 6)
    (2, 0.904837, True)
    """
    delay = dead_time_s / dt_s
    m = int(delay)
    f = delay - m
    a = math.exp(-dt_s / tau_s)
    a1 = math.exp(-(1.0 - f) * dt_s / tau_s)
    return a, m, gain * (1.0 - a1), gain * (a1 - a)

