"""The identified plant of Table 5: a switched FOPDT cascade duty -> face -> air.

::

    face:  tau_D(d) dTf/dt = T_amb + Omega_h max(D(t - L_h), 0) + Omega_c min(D(t - L_c), 0) - Tf
    air:   tau_T   dTa/dt = T_amb + Gamma (Tf(t - L_T) - T_amb) - Ta

Omega is degC of face per unit duty from the D = 0 (ambient) steady state (the reading of Table 5
in docs/models.md), so the steady face spans T_amb - 34.67 ... T_amb + 144.93 degC. The face time
constant is the heating one while the delayed duty heats (or, at zero duty, while the face is above
ambient) and the cooling one otherwise. Each state is advanced by its exact zero-order-hold
solution over the sample, and the delays are integer numbers of samples (rounded), so the model is
exact for a piecewise-constant duty on the sample grid.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from ..arrays import negative_part, positive_part, where
from ..fopdt import FopdtModel
from . import clamp_duty


@dataclass(frozen=True)
class FopdtPlantParams:
    air: FopdtModel        # G_T, face -> air
    heating: FopdtModel    # G_Dh, duty -> face
    cooling: FopdtModel    # G_Dc, duty -> face
    dt_s: float = 1.0

    @classmethod
    def from_models(cls, models, dt_s: float = 1.0) -> 'FopdtPlantParams':
        """From the mapping of :func:`peltier_chamber.core.config.load_models`."""
        return cls(models['G_T'], models['G_Dh'], models['G_Dc'], dt_s)


class FopdtPlant:
    """Switched FOPDT chamber (true temperatures; sensors are modelled separately)."""

    def __init__(self, params: FopdtPlantParams, ambient_c: float = 20.0) -> None:
        self.params = params
        h = params.dt_s
        self._n_h = max(1, round(params.heating.dead_time_s / h))
        self._n_c = max(1, round(params.cooling.dead_time_s / h))
        self._n_t = max(1, round(params.air.dead_time_s / h))
        self._a_h = math.exp(-h / params.heating.tau_s)
        self._a_c = math.exp(-h / params.cooling.tau_s)
        self._a_t = math.exp(-h / params.air.tau_s)
        self.reset(ambient_c)

    def reset(self, ambient_c: float, face_c: float | None = None,
              air_c: float | None = None) -> None:
        """Start at rest: duty history 0, face and air at the given values (default ambient)."""
        self.ambient_c = ambient_c
        self.face_c = ambient_c if face_c is None else face_c
        self.air_c = ambient_c if air_c is None else air_c
        n = max(self._n_h, self._n_c)
        self._duty = deque([0.0] * n, maxlen=n)
        self._face_hist = deque([self.face_c] * self._n_t, maxlen=self._n_t)
        self.t_s = 0.0

    def step(self, duty: float) -> None:
        """Apply ``duty`` for one sample and advance the states."""
        duty = clamp_duty(duty)
        p = self.params
        hist = self._duty
        d_h = hist[-self._n_h]  # duty L_h ago
        d_c = hist[-self._n_c]
        hist.append(duty)
        amb = self.ambient_c
        drive = p.heating.gain * positive_part(d_h) + p.cooling.gain * negative_part(d_c)
        target = amb + drive
        heating = (drive > 0) | ((drive == 0) & (self.face_c >= amb))
        a = where(heating, self._a_h, self._a_c)
        face_delayed = self._face_hist[0]
        self._face_hist.append(self.face_c)
        self.face_c = target + (self.face_c - target) * a
        air_target = amb + p.air.gain * (face_delayed - amb)
        self.air_c = air_target + (self.air_c - air_target) * self._a_t
        self.t_s += p.dt_s
