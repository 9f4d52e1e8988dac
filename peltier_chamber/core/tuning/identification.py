"""FOPDT identification from step-test data (the paper's section 2.6, Table 5; ``docs/models.md``).

Two methods, both reported by ``peltier-chamber identify``:

* :func:`fit_step_paper` - the paper's procedure: fit ``kappa Lambda (1 - e^(-t/T))`` to the
  response from the step instant, ignoring the delay, then read the dead time as the first time
  the response leaves the pre-step noise band (3 sigma, at least 1 % of the change).
* :func:`fit_least_squares` - a simulation-error least-squares fit of (kappa, T, theta) with a
  fractional dead time (the exact ZOH discretisation of the Smith predictor, so any sampled input
  works, not only a clean step), seeded by the two-point method of :func:`two_point`
  (28.3 % and 63.2 % times: T = 1.5 (t63 - t28), theta = t63 - T).

Data that does not settle (less than 3 fitted time constants after the step), or whose change is
buried in noise, is refused with :class:`DataError` instead of returning a number.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import lfilter

from ..errors import DataError
from ..fopdt import FopdtModel, zoh_coefficients


@dataclass(frozen=True)
class FopdtFit:
    model: FopdtModel
    method: str
    rmse: float
    samples: int


def _uniform_dt(t_s: np.ndarray) -> float:
    d = np.diff(t_s)
    if d.size < 10 or np.any(d <= 0):
        raise DataError('identification: need >= 11 samples with increasing time')
    h = float(np.median(d))
    if np.max(np.abs(d - h)) > 1e-6 * max(h, 1.0) + 1e-9:
        raise DataError(f'identification: sampling is not uniform (median {h} s, '
                        f'range {d.min()}..{d.max()} s)')
    return h


def simulate_fopdt(u, h: float, gain: float, tau_s: float, dead_time_s: float) -> np.ndarray:
    """Response (deviation) to the sampled, zero-order-held input deviation ``u``."""
    u = np.asarray(u, dtype=float)
    a, m, b0, b1 = zoh_coefficients(gain, tau_s, dead_time_s, h)

    def shifted(k):
        return np.concatenate([np.zeros(min(k, u.size)), u[:max(u.size - k, 0)]])
    drive = b0 * shifted(m) + b1 * shifted(m + 1)
    return lfilter([0.0, 1.0], [1.0, -a], drive)


def _step_split(t_s, u):
    du = np.abs(np.diff(u))
    k = int(np.argmax(du))
    if du[k] == 0:
        raise DataError('identification: the input never changes (no step in the data)')
    return k + 1, float(u[k + 1] - u[k])


def _baseline(y, k_step):
    pre = y[:k_step]
    if pre.size < 3:
        raise DataError('identification: need >= 3 samples before the step for the baseline')
    return float(pre.mean()), float(pre.std(ddof=1))


def _check_quality(change, noise_sd, tau_s, after_s, what):
    if abs(change) < 10 * noise_sd:
        raise DataError(f'{what}: the response change {change:.3g} is under 10x the noise '
                        f'({noise_sd:.3g}): too noisy to fit')
    if after_s < 3 * tau_s:
        raise DataError(f'{what}: the data does not reach steady state: fitted T = {tau_s:.0f} s '
                        f'but only {after_s:.0f} s recorded after the step (need >= 3 T)')


def two_point(t_s, y, k_step: int, y0: float, amplitude: float) -> tuple[float, float, float]:
    """Seed (kappa, T, theta) from the 28.3 % and 63.2 % crossing times."""
    y = np.asarray(y, dtype=float)
    tail = y[-max(len(y) // 10, 3):].mean()
    change = tail - y0
    frac = (y[k_step:] - y0) / change
    t_rel = np.asarray(t_s)[k_step:] - t_s[k_step - 1]
    i28 = int(np.argmax(frac >= 0.283))
    i63 = int(np.argmax(frac >= 0.632))
    T = max(1.5 * (t_rel[i63] - t_rel[i28]), 1e-3)
    theta = max(t_rel[i63] - T, 0.0)
    return change / amplitude, T, theta


def fit_step_paper(t_s, u, y, what: str = 'step') -> FopdtFit:
    """The paper's two-stage fit (module docstring)."""
    t = np.asarray(t_s, dtype=float)
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    _uniform_dt(t)
    k, amp = _step_split(t, u)
    y0, sd = _baseline(y, k)
    t_rel = t[k:] - t[k - 1]
    dy = y[k:] - y0
    kappa0, T0, _ = two_point(t, y, k, y0, amp)
    _check_quality(kappa0 * amp, sd, 0.0, t_rel[-1], what)

    def resid(p):
        return p[0] * amp * (1 - np.exp(-t_rel / p[1])) - dy
    sol = least_squares(resid, [kappa0, T0 + 1.0], bounds=([-np.inf, 1e-3], [np.inf, np.inf]))
    kappa, T = (float(v) for v in sol.x)
    _check_quality(kappa * amp, sd, T, t_rel[-1], what)
    band = max(3 * sd, 0.01 * abs(kappa * amp))
    left = np.nonzero(np.abs(dy) > band)[0]
    theta = float(t_rel[left[0]]) if left.size else 0.0
    theta = max(theta, float(np.diff(t).mean()))
    model = FopdtModel(kappa, T, theta)
    pred = np.concatenate([np.zeros(k), simulate_fopdt(u[k:] - u[k - 1], t[1] - t[0], kappa, T,
                                                       theta)]) + y0
    return FopdtFit(model, 'paper', float(np.sqrt(np.mean((pred - y) ** 2))), int(t.size))


def fit_least_squares(t_s, u, y, what: str = 'step', k_step: int | None = None) -> FopdtFit:
    """Simulation-error least squares with a fractional dead time (module docstring).

    ``k_step`` is the first sample after the excitation began (default: the largest input
    change); for a path whose input is itself a response (face -> air), pass the duty step's.
    """
    t = np.asarray(t_s, dtype=float)
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    h = _uniform_dt(t)
    if k_step is None:
        k, amp = _step_split(t, u)
    else:
        k = k_step
        amp = float(u[-max(len(u) // 10, 3):].mean() - u[:k].mean())
    y0, sd = _baseline(y, k)
    kappa0, T0, th0 = two_point(t, y, k, y0, amp)
    _check_quality(kappa0 * amp, sd, 0.0, t[-1] - t[k - 1], what)  # noise first, then settling
    T0 = min(max(T0, h), 1e6)
    th0 = min(max(th0, h), t[-1] / 4)
    du = u - u[:k].mean()
    dy = y - y0

    def resid(p):
        return simulate_fopdt(du, h, p[0], math.exp(p[1]), p[2]) - dy
    sol = least_squares(resid, [kappa0, math.log(T0), th0],
                        bounds=([-np.inf, math.log(h / 10), 0.0], [np.inf, math.log(1e7), t[-1] / 2]),
                        x_scale=[abs(kappa0) or 1.0, 1.0, max(T0 / 10, h)])
    kappa, T, theta = float(sol.x[0]), math.exp(sol.x[1]), float(sol.x[2])
    _check_quality(kappa * amp, sd, T, t[-1] - t[k - 1], what)
    model = FopdtModel(kappa, T, max(theta, 1e-6))
    return FopdtFit(model, 'least-squares', float(np.sqrt(np.mean(sol.fun ** 2))), int(t.size))


def identify_step_test(t_s, duty, face_c, air_c) -> dict[str, dict[str, FopdtFit]]:
    """Both paths of a chamber step test: duty -> face (both methods), face -> air (LS)."""
    t = np.asarray(t_s, dtype=float)
    k, _ = _step_split(t, np.asarray(duty, dtype=float))
    return {'G_D': {'paper': fit_step_paper(t, duty, face_c, 'duty -> face'),
                    'least-squares': fit_least_squares(t, duty, face_c, 'duty -> face')},
            'G_T': {'least-squares': fit_least_squares(t, face_c, air_c, 'face -> air', k_step=k)}}


def step_test_on_plant(plant, *, duty_from: float, duty_to: float, settle_s: float,
                       record_s: float, pre_s: float = 300.0, air_sensor=None, face_sensor=None,
                       on_sample=None):
    """The identification experiment on a plant (simulated, or the device through
    :class:`~peltier_chamber.link.device_plant.DevicePlant`): settle at ``duty_from``, record
    ``pre_s`` of baseline, step to ``duty_to``, record ``record_s``. Returns (t, duty, face, air);
    ``on_sample(t, duty, face, air)`` sees each recorded sample as it is taken (a long test on
    hardware writes as it goes, so an interruption keeps what was recorded)."""
    h = plant.params.dt_s
    for _ in range(int(settle_s / h)):
        plant.step(duty_from)
    n = int((pre_s + record_s) / h)
    t = np.arange(n) * h
    duty = np.where(t >= pre_s, duty_to, duty_from)
    face = np.empty(n)
    air = np.empty(n)
    for i in range(n):
        face[i] = face_sensor.measure(plant.face_c) if face_sensor else plant.face_c
        air[i] = air_sensor.measure(plant.air_c) if air_sensor else plant.air_c
        if on_sample is not None:
            on_sample(float(t[i]), float(duty[i]), float(face[i]), float(air[i]))
        plant.step(float(duty[i]))
    return t, duty, face, air
