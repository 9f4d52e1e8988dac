"""The nonlinear chamber plant: eqs (12)-(16) of the paper plus the outer heatsink as a node,
calibrated on the hardware identification (Table 5); ``docs/models.md`` derives it.

Nodes (temperatures in degC, capacities in J/K):

* (12) air  C_a dT_a/dt = (T_c - T_a)/R_theta - AU (T_a - T_amb) - hA_L (T_a - T_L) + Q_door
* (13) cell C_c dT_c/dt = q_in - (T_c - T_a)/R_theta + L_v m_cond
* sink      C_s dT_s/dt = (P_e - q_in) - (T_s - T_amb)/R_s   (outer heatsink, fan-forced)
* load      C_L dT_L/dt = hA_L (T_a - T_L)             (product, e.g. 4 kg of tomatoes)
* vapour    V d(rho_v)/dt = -m_cond + Vdot_door (rho_v,amb - rho_v)

q_in = N_c q_cell is eq. (14) with the current of eq. (15) and V_cell = V_CC |D| (eq. 16); D > 0
heats (the inner face is the module's hot side), D < 0 cools (the inner face is the cold side).
The paper puts the outer face at ambient; here it is the heatsink node, which receives what the
modules release outside (eq. 4: P_e - q_in) and rejects it through its fan film R_s. In cooling
it runs 30-35 K above ambient, which is what cuts the cooling to Table 5's Omega_cool; with
``r_sink_k_per_w = 0`` the outer face is at ambient as in the paper. R_theta and AU may be
linear in their film temperature (slopes; 0 in the default calibration).
Condensation: the fan drives ``condensation_m3_per_s`` of air past the cold heatsink, whose
vapour above saturation at T_c condenses (or freezes below 0 degC) and drains; its latent heat
is released on the cell node. A door opening exchanges ``exchange_m3_per_s`` of chamber air with
room air: a sensible and a latent load.

What the controllers see (``face_c``, ``air_c``) is each node temperature at its sensor: a
transport delay then a first-order lag (the NTC bead on the face, the SHTC3 in its housing); the
electrical sensor models (noise, resolution, ADC) are applied on top by
:mod:`~peltier_chamber.core.plant.sensors`. Integration: explicit Euler at the sample time (the
fastest thermal node, the heatsink, has tau = C_s / (1/R_s + the modules' conductance) ~ 3.5 min,
so the error per 1 s step is < 0.5 % of the change); sensor lags are exact.
"""
from __future__ import annotations

import math
import os
from collections import deque
from dataclasses import dataclass, replace
from pathlib import Path
from typing import NamedTuple

from ..arrays import clip, exp, positive_part, where
from ..errors import ConfigError, require
from . import clamp_duty
from .peltier import TecModule, heat_flows

KELVIN = 273.15
RHO_CP_AIR = 1.2 * 1005.0          # J/(m3 K), room air
R_VAPOUR = 461.5                   # J/(kg K)
L_CONDENSE = 2.50e6                # J/kg, vapour -> water
L_DEPOSIT = 2.83e6                 # J/kg, vapour -> ice (heatsink below 0 degC)


def saturation_vapour_density(t_c: float) -> float:
    """kg/m3 at saturation (Magnus, over water >= 0 degC, over ice below)."""
    water = t_c >= 0.0
    p = 611.2 * exp(where(water, 17.62, 22.46) * t_c / (where(water, 243.12, 272.62) + t_c))
    return p / (R_VAPOUR * (t_c + KELVIN))


@dataclass(frozen=True)
class PhysicalPlantParams:
    """Every constant of the plant; the nominal values live in ``config/plant.yaml`` only."""

    module: TecModule
    cells: int
    v_cc_v: float
    r_theta_k_per_w: float
    r_theta_slope_per_k: float
    au_w_per_k: float
    au_slope_per_k: float
    c_air_j_per_k: float
    c_cell_j_per_k: float
    r_sink_k_per_w: float
    c_sink_j_per_k: float
    load_mass_kg: float
    load_c_j_per_kg_k: float
    load_ha_w_per_k: float
    face_lag_s: float
    face_delay_s: float
    air_lag_s: float
    air_delay_s: float
    volume_m3: float
    initial_rh: float
    ambient_rh: float
    condensation_m3_per_s: float
    door_exchange_m3_per_s: float
    dt_s: float = 1.0

    def __post_init__(self) -> None:
        positive = ('v_cc_v', 'r_theta_k_per_w', 'au_w_per_k', 'c_air_j_per_k', 'c_cell_j_per_k',
                    'load_c_j_per_kg_k', 'volume_m3', 'dt_s')
        for name in positive:
            v = getattr(self, name)
            require(isinstance(v, (int, float)) and math.isfinite(v) and v > 0,
                    'PhysicalPlantParams', name, v, 'a finite number > 0')
        for name in ('r_sink_k_per_w', 'c_sink_j_per_k', 'load_mass_kg', 'load_ha_w_per_k',
                     'face_lag_s', 'face_delay_s',
                     'air_lag_s', 'air_delay_s', 'condensation_m3_per_s',
                     'door_exchange_m3_per_s'):
            v = getattr(self, name)
            require(isinstance(v, (int, float)) and math.isfinite(v) and v >= 0,
                    'PhysicalPlantParams', name, v, 'a finite number >= 0')
        for name in ('initial_rh', 'ambient_rh'):
            v = getattr(self, name)
            require(math.isfinite(v) and 0 <= v <= 1, 'PhysicalPlantParams', name, v,
                    'a fraction in [0, 1]')
        require(self.r_sink_k_per_w == 0 or self.c_sink_j_per_k > 0, 'PhysicalPlantParams',
                'c_sink_j_per_k', self.c_sink_j_per_k,
                '> 0 when r_sink_k_per_w > 0 (a heatsink node needs a heat capacity)')
        require(isinstance(self.cells, int) and self.cells > 0, 'PhysicalPlantParams', 'cells',
                self.cells, 'a positive integer')
        for t in (-40.0, 180.0):   # the film lines must stay physical over the whole range
            require(self.r_theta(t, t) > 0, 'PhysicalPlantParams', 'r_theta_slope_per_k',
                    self.r_theta_slope_per_k, f'R_theta > 0 at a {t} degC film')
            require(self.au(t, t) > 0, 'PhysicalPlantParams', 'au_slope_per_k',
                    self.au_slope_per_k, f'AU > 0 at a {t} degC wall')

    def r_theta(self, cell_c: float, air_c: float) -> float:
        """Face -> air resistance (K/W), linear in the face film temperature."""
        return self.r_theta_k_per_w + self.r_theta_slope_per_k * (0.5 * (cell_c + air_c) - 20.0)

    def au(self, air_c: float, ambient_c: float) -> float:
        """Wall conductance (W/K), linear in the mean wall temperature."""
        return self.au_w_per_k + self.au_slope_per_k * (0.5 * (air_c + ambient_c) - 20.0)


# config key (section.key) -> PhysicalPlantParams field
_KEYS = {
    'module.cells': 'cells', 'module.v_cc_v': 'v_cc_v',
    'thermal.r_theta_k_per_w': 'r_theta_k_per_w',
    'thermal.r_theta_slope_per_k': 'r_theta_slope_per_k', 'thermal.au_w_per_k': 'au_w_per_k',
    'thermal.au_slope_per_k': 'au_slope_per_k', 'thermal.c_air_j_per_k': 'c_air_j_per_k',
    'thermal.c_cell_j_per_k': 'c_cell_j_per_k',
    'sink.r_k_per_w': 'r_sink_k_per_w', 'sink.c_j_per_k': 'c_sink_j_per_k',
    'load.mass_kg': 'load_mass_kg',
    'load.c_j_per_kg_k': 'load_c_j_per_kg_k', 'load.ha_w_per_k': 'load_ha_w_per_k',
    'sensors.face_lag_s': 'face_lag_s', 'sensors.face_delay_s': 'face_delay_s',
    'sensors.air_lag_s': 'air_lag_s', 'sensors.air_delay_s': 'air_delay_s',
    'humidity.volume_m3': 'volume_m3', 'humidity.initial_rh': 'initial_rh',
    'humidity.ambient_rh': 'ambient_rh',
    'humidity.condensation_m3_per_s': 'condensation_m3_per_s',
    'door.exchange_m3_per_s': 'door_exchange_m3_per_s',
}
_MODULE_KEYS = ('v_max_v', 'i_max_a', 'dt_max_k', 't_h0_k')


def load_plant_params(path: str | os.PathLike | None = None, dt_s: float = 1.0,
                      **overrides) -> PhysicalPlantParams:
    """``config/plant.yaml`` -> params; errors name the file and the dotted key."""
    from ..config import _number, _section, config_dir, read_params_file
    path = Path(path) if path else config_dir() / 'plant.yaml'
    root = read_params_file(path).get('plant')
    if not isinstance(root, dict):
        raise ConfigError(f'{path}: missing key plant')
    values = {}

    def number(section, key):
        # the one YAML number check (finite, not a bool), naming the file and the dotted key;
        # the value as written (an int stays an int: cells)
        sec = _section(root, section, path, 'plant.')
        _number(sec, key, path, f'plant.{section}.')
        return sec[key]
    for section in root:
        known = {k.split('.')[1] for k in _KEYS if k.startswith(section + '.')}
        known |= set(_MODULE_KEYS) if section == 'module' else set()
        unknown = sorted(set(root[section]) - known) if isinstance(root[section], dict) else []
        if unknown:
            raise ConfigError(f'{path}: unknown key(s) plant.{section}.{unknown[0]} (a wrong '
                              f'unit suffix?); known: {sorted(known)}')
    for dotted, fld in _KEYS.items():
        values[fld] = number(*dotted.split('.'))
    try:
        module = TecModule.from_datasheet(*(number('module', k) for k in _MODULE_KEYS))
        return replace(PhysicalPlantParams(module=module, dt_s=dt_s, **values), **overrides)
    except ConfigError as exc:
        raise ConfigError(f'{path}: {exc}') from None


class PhysicalPlant:
    """Eqs (12)-(16) with load, humidity, door openings and sensor-side lags and delays."""

    def __init__(self, params: PhysicalPlantParams, ambient_c: float = 20.0) -> None:
        self.params = params
        p = params
        h = p.dt_s
        m = p.module
        self._r, self._k, self._s = m.r_ohm, m.k_w_per_k, m.s_v_per_k
        self._n_face = max(0, round(p.face_delay_s / h))
        self._n_air = max(0, round(p.air_delay_s / h))
        self._a_face = 1.0 - math.exp(-h / p.face_lag_s) if p.face_lag_s > 0 else 1.0
        self._a_air = 1.0 - math.exp(-h / p.air_lag_s) if p.air_lag_s > 0 else 1.0
        self._c_load = p.load_mass_kg * p.load_c_j_per_kg_k
        self._sink = p.r_sink_k_per_w > 0     # else the outer face is at ambient (eq. 14)
        self.door_open = False
        self.reset(ambient_c)

    # --- state ------------------------------------------------------------------------------
    def reset(self, ambient_c: float, face_c: float | None = None,
              air_c: float | None = None, sink_c: float | None = None) -> None:
        """At rest: cell at ``face_c``, air and load at ``air_c``, outer heatsink at ``sink_c``
        (defaults: ambient)."""
        p = self.params
        self.ambient_c = ambient_c
        self.cell_c = ambient_c if face_c is None else face_c
        self.sink_c = ambient_c if sink_c is None else sink_c
        self.chamber_air_c = ambient_c if air_c is None else air_c
        self.load_c = self.chamber_air_c
        self.vapour_kg_m3 = p.initial_rh * saturation_vapour_density(self.chamber_air_c)
        self._face_line = deque([self.cell_c] * (self._n_face + 1), maxlen=self._n_face + 1)
        self._air_line = deque([self.chamber_air_c] * (self._n_air + 1), maxlen=self._n_air + 1)
        self.face_c = self.cell_c
        self.air_c = self.chamber_air_c
        self.current_a = 0.0
        self.power_w = 0.0
        self.heat_into_chamber_w = 0.0
        self.heat_rejected_w = 0.0
        self.heat_absorbed_w = 0.0
        self.condensate_kg = 0.0
        self.energy_j = 0.0
        self.t_s = 0.0

    @property
    def relative_humidity(self) -> float:
        return clip(self.vapour_kg_m3 / saturation_vapour_density(self.chamber_air_c), 0.0, 1.0)

    def module_flows(self, duty: float, cell_c: float, sink_c: float | None = None
                     ) -> tuple[float, float, float, float, float]:
        """(current A, electrical power W, heat into the chamber side W, heat absorbed at the
        cold side W, heat released at the hot side W) of all N_c modules at ``duty``, inner face
        ``cell_c`` and outer heatsink ``sink_c`` (default: the plant's; eqs 2-4, 14-16)."""
        n = self.params.cells
        v = self.params.v_cc_v * abs(duty)                               # eq. (16)
        t_in = cell_c + KELVIN
        if sink_c is None:
            sink_c = self.sink_c if self._sink else self.ambient_c
        t_out = sink_c + KELVIN
        heating = duty >= 0      # heating: inner face = hot side; cooling: the cold side
        t_h, t_c = where(heating, t_in, t_out), where(heating, t_out, t_in)
        r, k, s = self._r, self._k, self._s
        i = positive_part(v - s * (t_h - t_c)) / r                       # eq. (15)
        q_c, q_h, p_e = heat_flows(i, t_h, t_c, r, k, s)                 # eqs (2)-(4)
        q_in = where(heating, q_h, -q_c)                                 # eq. (14)
        return i, n * p_e, n * q_in, n * q_c, n * q_h

    def step(self, duty: float) -> None:
        """Hold ``duty`` (signed, + heats) for one sample and advance every state."""
        duty = clamp_duty(duty)
        p = self.params
        h = p.dt_s
        tc, ta, amb = self.cell_c, self.chamber_air_c, self.ambient_c
        ts = self.sink_c if self._sink else amb
        i, p_e, q_in, q_c, q_h = self.module_flows(duty, tc, ts)
        q_face = (tc - ta) / p.r_theta(tc, ta)
        q_wall = p.au(ta, amb) * (ta - amb)
        q_load = p.load_ha_w_per_k * (ta - self.load_c) if self._c_load > 0 else 0.0
        # humidity: condensation / deposition on the cold heatsink, door exchange
        rho = self.vapour_kg_m3
        excess = rho - saturation_vapour_density(tc)
        m_cond = p.condensation_m3_per_s * positive_part(excess)            # kg/s
        q_latent = m_cond * where(tc >= 0, L_CONDENSE, L_DEPOSIT)
        d_rho = -m_cond
        q_door = 0.0
        if self.door_open:
            flow = p.door_exchange_m3_per_s
            q_door = RHO_CP_AIR * flow * (amb - ta)
            d_rho = d_rho + flow * (p.ambient_rh * saturation_vapour_density(amb) - rho)
        self.cell_c = tc + h * (q_in - q_face + q_latent) / p.c_cell_j_per_k       # eq. (13)
        if self._sink:   # outer heatsink: gets P_e - q_in (eq. 4), fan-forced film to ambient
            self.sink_c = ts + h * (p_e - q_in - (ts - amb) / p.r_sink_k_per_w) / p.c_sink_j_per_k
        self.chamber_air_c = ta + h * (q_face - q_wall - q_load + q_door) / p.c_air_j_per_k
        if self._c_load > 0:
            self.load_c = self.load_c + h * q_load / self._c_load
        self.vapour_kg_m3 = positive_part(rho + h * d_rho / p.volume_m3)
        self.condensate_kg = self.condensate_kg + h * m_cond
        # bookkeeping of this sample (eq. 4: P_e = Q_h - Q_c)
        self.current_a = i
        self.power_w = p_e
        self.heat_into_chamber_w = q_in
        self.heat_rejected_w = q_h
        self.heat_absorbed_w = q_c
        self.energy_j = self.energy_j + h * p_e
        # what the sensors see: transport delay, then a first-order lag
        fl = self._face_line
        fl.append(self.cell_c)
        self.face_c = self.face_c + self._a_face * (fl[0] - self.face_c)
        al = self._air_line
        al.append(self.chamber_air_c)
        self.air_c = self.air_c + self._a_air * (al[0] - self.air_c)
        self.t_s += h


class SteadyState(NamedTuple):
    """A constant-duty equilibrium of the plant (degC, A, W)."""

    cell_c: float
    air_c: float
    current_a: float
    sink_c: float
    power_w: float
    heat_into_chamber_w: float


def steady_state(params: PhysicalPlantParams, duty: float, ambient_c: float = 20.0
                 ) -> SteadyState:
    """The equilibrium at constant ``duty`` with no condensation and no load flow: the root of
    eqs (12)-(13) and of the heatsink balance with every dT/dt = 0. Nested scalar roots
    (``scipy.optimize.brentq``): for a given cell temperature the air and heatsink balances are
    each monotone in their own node, and what is left is monotone in the cell temperature."""
    from scipy.optimize import brentq     # here: importing scipy.optimize costs ~0.5 s
    plant = PhysicalPlant(replace(params, condensation_m3_per_s=0.0), ambient_c)
    p = params

    def air_for(tc):   # air balance: (tc - ta)/R(tc, ta) = AU(ta) (ta - amb), monotone in ta
        if tc == ambient_c:
            return tc
        def f(ta):
            return (tc - ta) / p.r_theta(tc, ta) - p.au(ta, ambient_c) * (ta - ambient_c)
        return brentq(f, min(tc, ambient_c), max(tc, ambient_c), xtol=1e-12)

    def sink_for(tc):  # heatsink balance: P_e - q_in = (ts - amb)/R_sink, decreasing in ts
        if p.r_sink_k_per_w == 0:
            return ambient_c

        def f(ts):
            _, p_e, q_in, _, _ = plant.module_flows(duty, tc, ts)
            return p_e - q_in - (ts - ambient_c) / p.r_sink_k_per_w
        return brentq(f, ambient_c - 300.0, ambient_c + 500.0, xtol=1e-12)

    def residual(tc):
        ta, ts = air_for(tc), sink_for(tc)
        return plant.module_flows(duty, tc, ts)[2] - (tc - ta) / p.r_theta(tc, ta)
    tc = brentq(residual, ambient_c - 150.0, ambient_c + 300.0, xtol=1e-10)
    ts = sink_for(tc)
    i, p_e, q_in, _, _ = plant.module_flows(duty, tc, ts)
    return SteadyState(tc, air_for(tc), i, ts, p_e, q_in)
