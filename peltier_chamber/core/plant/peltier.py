"""Peltier (TEC) module physics, section 2.1 of the paper (eqs 1-11), temperatures in kelvin.

The module is described by its electrical resistance R, thermal conductance K and Seebeck
coefficient S, derived from four datasheet figures (eqs 9-11; Table 1 for the TEC1-12708). With
a drive voltage V and the hot/cold side temperatures, the current is the one left over by the
Seebeck back-EMF, I = (V - S (T_h - T_c)) / R (the physical form of eq. 15: the back-EMF always
opposes the drive while the module pumps uphill, which is what reproduces Table 2), and

* (3)  Q_c = S I T_c - 1/2 I^2 R - K (T_h - T_c)     heat absorbed at the cold side
* (4)  Q_h = S I T_h + 1/2 I^2 R - K (T_h - T_c)     heat released at the hot side
* (2)  P_e = V I = S (T_h - T_c) I + R I^2 = Q_h - Q_c
* (5)  COP_c = Q_c / P_e, COP_h = Q_h / P_e = 1 + COP_c
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import require


@dataclass(frozen=True)
class TecModule:
    """R (ohm), K (W/K), S (V/K) of one module."""

    r_ohm: float
    k_w_per_k: float
    s_v_per_k: float

    def __post_init__(self) -> None:
        for name in ('r_ohm', 'k_w_per_k', 's_v_per_k'):
            v = getattr(self, name)
            require(isinstance(v, (int, float)) and math.isfinite(v) and v > 0, 'TecModule', name,
                    v, 'a finite number > 0')

    @classmethod
    def from_datasheet(cls, v_max: float, i_max: float, dt_max_k: float, t_h0_k: float
                       ) -> 'TecModule':
        """Eqs (9)-(11) from V_max (V), I_max (A), dT_max (K) at hot side T_h0 (K)."""
        for name, v in (('v_max', v_max), ('i_max', i_max), ('dt_max_k', dt_max_k),
                        ('t_h0_k', t_h0_k)):
            require(math.isfinite(v) and v > 0, 'TecModule.from_datasheet', name, v, '> 0')
        require(dt_max_k < t_h0_k, 'TecModule.from_datasheet', 'dt_max_k', dt_max_k,
                f'below t_h0_k = {t_h0_k}')
        r = (t_h0_k - dt_max_k) * v_max / (t_h0_k * i_max)                        # eq. (9)
        k = (t_h0_k - dt_max_k) * v_max * i_max / (2.0 * t_h0_k * dt_max_k)        # eq. (10)
        s = v_max / t_h0_k                                                         # eq. (11)
        return cls(r, k, s)

    def current(self, v: float, t_hot_k: float, t_cold_k: float) -> float:
        """Eq. (15), physical form: I = max(V - S (T_h - T_c), 0) / R (the H-bridge does not let
        the Seebeck voltage drive a reverse current)."""
        return max(v - self.s_v_per_k * (t_hot_k - t_cold_k), 0.0) / self.r_ohm

    def heat_flows(self, i: float, t_hot_k: float, t_cold_k: float) -> tuple[float, float, float]:
        """(Q_c, Q_h, P_e) in W for current ``i`` (eqs 2-4)."""
        return heat_flows(i, t_hot_k, t_cold_k, self.r_ohm, self.k_w_per_k, self.s_v_per_k)

    def cop_cooling(self, i: float, t_hot_k: float, t_cold_k: float) -> float:
        q_c, _, p = self.heat_flows(i, t_hot_k, t_cold_k)
        return q_c / p if p > 0 else math.nan                                      # eq. (5)


def heat_flows(i, t_hot_k, t_cold_k, r_ohm: float, k_w_per_k: float, s_v_per_k: float):
    """(Q_c, Q_h, P_e) in W of one module for current ``i`` (A) between its hot and cold sides
    (K): eqs (2)-(4), written once (scalars or numpy arrays, e.g. Figure 2's grid and a batch
    of plants).

    >>> q_c, q_h, p_e = heat_flows(2.0, 300.0, 280.0, 1.41, 0.772, 0.0517)  # 28.952 - 2.82 - 15.44
    >>> round(q_c, 3), round(q_h - q_c - p_e, 12)
    (10.692, 0.0)
    """
    dt = t_hot_k - t_cold_k
    joule = 0.5 * i * i * r_ohm
    q_c = s_v_per_k * i * t_cold_k - joule - k_w_per_k * dt                        # eq. (3)
    q_h = s_v_per_k * i * t_hot_k + joule - k_w_per_k * dt                         # eq. (4)
    p_e = s_v_per_k * dt * i + r_ohm * i * i                                       # eq. (2)
    return q_c, q_h, p_e


# Table 1: TEC1-12708 datasheet figures.
TEC1_12708 = dict(v_max=15.4, i_max=8.5, dt_max_k=66.0, t_h0_k=298.0)


def figure2_curves(module: TecModule, t_hot_k: float = 298.0, *, currents_a=None,
                   delta_ts_k=(10.0, 20.0, 30.0, 40.0, 50.0, 60.0)) -> dict[str, np.ndarray]:
    """The data of the paper's Figure 2: Q_c, Q_h and COP_c against current for several
    dT = T_h - T_c at a fixed hot side, as arrays of shape (len(delta_ts), len(currents))."""
    i = np.linspace(0.05, 8.5, 170) if currents_a is None else np.asarray(currents_a, float)
    d = np.asarray(delta_ts_k, float)[:, None]
    q_c, q_h, p_e = heat_flows(i, t_hot_k, t_hot_k - d, module.r_ohm, module.k_w_per_k,
                               module.s_v_per_k)
    return {'current_a': i, 'delta_t_k': d[:, 0], 'q_c_w': q_c, 'q_h_w': q_h,
            'p_e_w': p_e, 'cop_c': q_c / p_e}
