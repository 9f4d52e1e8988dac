"""Filtered Smith predictor, eq. (22).

::

    Y_hat(s) = F_nu(s) [Y(s) - G~(s) e^(-theta s) U(s)] + G~(s) U(s),  F_nu = 1/(nu theta s + 1)

G~ is the delay-free FOPDT model kappa/(T s + 1), discretised exactly (zero-order hold) at the
sample time h: ``x_{k+1} = a x_k + kappa (1 - a) u_k`` with ``a = exp(-h/T)``. The delayed
branch G~ e^(-theta s) is the exact ZOH discretisation with a fractional delay
theta = (m + f) h, 0 <= f < 1 (modified z-transform)::

    xd_{k+1} = a xd_k + kappa (1 - a1) u_{k-m} + kappa (a1 - a) u_{k-m-1},  a1 = exp(-(1-f) h/T)

so an integer delay (f = 0) is the pure shift of the delay-free model. The delay line holds the
*applied* inputs (what really reached the plant), and the filter F_nu is discretised exactly
too (``z_k = af z_{k-1} + (1 - af)(y_k - xd_k)``, ``af = exp(-h/(nu theta))``). Y_hat replaces
y in the control law.

Per sample: ``y_hat = predict(y)``, the controller computes u, then ``advance(u_applied)``.

References
----------
Garrido-Lopez et al., Sensors 2025, 25(21), 6689, eq. (22); J. E. Normey-Rico, E. F. Camacho,
Control of Dead-time Processes, Springer 2007, ch. 5 (filtered Smith predictor).
"""
from __future__ import annotations

import math

import numpy as np

from ..arrays import is_batch, where
from ..fopdt import FopdtModel, zoh_coefficients


class SmithPredictor:
    """Filtered Smith predictor for one loop, with a switchable model.

    Parameters
    ----------
    model : FopdtModel
        Loop model G~ e^(-theta s).
    nu : float
        Filter ratio nu > 0 of F_nu = 1/(nu theta s + 1).
    dt_s : float
        Sample time h > 0.
    max_dead_time_s : float, optional
        Longest dead time of any model this predictor will be switched to (sizes the delay
        line); defaults to the model's.
    """

    __slots__ = ('_model', '_nu', '_h', '_a', '_b', '_m', '_bd0', '_bd1', '_af', '_buf', '_pos',
                 '_x', '_xd', '_z', '_yhat', '_y', '_cols')

    def __init__(self, model: FopdtModel, nu: float, dt_s: float,
                 max_dead_time_s: float | None = None) -> None:
        if not (dt_s > 0 and math.isfinite(dt_s)):
            raise ValueError(f'SmithPredictor: dt_s = {dt_s!r}: the sample time must be > 0 s')
        self._h = dt_s
        longest = max(model.dead_time_s, max_dead_time_s or 0.0)
        self._buf = [0.0] * (int(longest / dt_s) + 2)
        self._cols = None            # a batch: the delay line is an (n, B) array
        self._pos = 0
        self._x = 0.0
        self._xd = 0.0
        self._z = 0.0
        self._yhat = 0.0
        self._y = 0.0
        self._configure(model, nu)

    def _configure(self, model: FopdtModel, nu: float) -> None:
        if not (math.isfinite(nu) and nu > 0):
            raise ValueError(f'SmithPredictor: nu = {nu!r}: must be a finite number > 0')
        h = self._h
        a, m, bd0, bd1 = zoh_coefficients(model.gain, model.tau_s, model.dead_time_s, h)
        if m + 2 > len(self._buf):
            raise ValueError(f'SmithPredictor: dead time {model.dead_time_s} s exceeds the delay '
                             f'line sized for {(len(self._buf) - 2) * h} s (max_dead_time_s)')
        self._model = model
        self._nu = nu
        self._a = a
        self._b = model.gain * (1.0 - a)
        self._m = m
        self._bd0 = bd0
        self._bd1 = bd1
        self._af = math.exp(-h / (nu * model.dead_time_s))

    @property
    def model(self) -> FopdtModel:
        return self._model

    @property
    def nu(self) -> float:
        return self._nu

    def reset(self, u0: float, y0: float) -> None:
        """Steady state for input ``u0`` with measurement ``y0``: the next prediction is y0.
        Arrays (a batch of scenarios) make the delay line an (n, B) array."""
        if is_batch(u0) or is_batch(y0):
            width = np.broadcast(u0, y0).shape[0]
            self._buf = np.tile(np.broadcast_to(np.asarray(u0, dtype=float), (width,)),
                                (len(self._buf), 1))
            self._cols = np.arange(width)
        else:
            for k in range(len(self._buf)):
                self._buf[k] = u0
        self._x = self._xd = self._model.gain * u0
        self._z = y0 - self._xd
        self._yhat = y0
        self._y = y0

    def predict(self, y: float) -> float:
        """Y_hat for the current measurement (eq. 22); the filter state advances."""
        self._z = self._af * self._z + (1.0 - self._af) * (y - self._xd)
        self._y = y
        self._yhat = self._z + self._x
        return self._yhat

    def _past(self, k: int) -> float:
        """Applied input k samples ago (k = 0: the latest)."""
        buf = self._buf
        return buf[(self._pos - k) % len(buf)]

    def advance(self, u_applied: float) -> None:
        """Push the applied input of this sample and advance both model branches."""
        buf = self._buf
        n = len(buf)
        pos = (self._pos + 1) % n
        buf[pos] = u_applied
        self._pos = pos
        m = self._m
        if m.__class__ is int:
            u_m, u_m1 = buf[(pos - m) % n], buf[(pos - m - 1) % n]
        else:                          # a batch whose scenarios run different models
            u_m, u_m1 = buf[(pos - m) % n, self._cols], buf[(pos - m - 1) % n, self._cols]
        self._x = self._a * self._x + self._b * u_applied
        self._xd = self._a * self._xd + self._bd0 * u_m + self._bd1 * u_m1

    def set_model(self, model: FopdtModel, nu: float | None = None, where_=None) -> None:
        """Switch to another model keeping the input history (heating <-> cooling).

        The delayed branch keeps its value; the delay-free branch is rebuilt from it by running
        the new model over the inputs still in flight (the last m inputs), so the prediction
        reflects exactly what has been applied but not yet seen. ``where_`` (a boolean array)
        switches only those scenarios of a batch.
        """
        if where_ is not None:
            self._switch_some(model, self._nu if nu is None else nu, where_)
            return
        same_model = model == self._model
        self._configure(model, self._nu if nu is None else nu)
        if same_model:
            return  # only the filter changed: the model branches stay as they are
        self._x = self._rebuilt_x()

    def _rebuilt_x(self):
        x = self._xd
        for k in range(self._m - 1, -1, -1):
            x = self._a * x + self._b * self._past(k)
        return x

    def _switch_some(self, model: FopdtModel, nu: float, mask) -> None:
        old = (self._a, self._b, self._m, self._bd0, self._bd1, self._af, self._x)
        self._configure(model, nu)
        new = (self._a, self._b, self._m, self._bd0, self._bd1, self._af, self._rebuilt_x())
        (self._a, self._b, self._m, self._bd0, self._bd1, self._af, self._x) = (
            where(mask, n, o) for n, o in zip(new, old))

    @property
    def measurement(self) -> float:
        """The last measurement given to :meth:`predict`."""
        return self._y

    @property
    def prediction(self) -> float:
        return self._yhat

    @property
    def model_outputs(self) -> tuple[float, float]:
        """(delay-free, delayed) model outputs for the current sample."""
        return self._x, self._xd
