"""Two-degree-of-freedom PID with derivative filter and back-calculation anti-windup, eq. (21).

The control law of every loop of the cascade (the paper's section 2.5; ``docs/controller.md``)::

    U(s) = Kp [ (lam R - Y) + (R - Y)/(Ti s) + Td s/(eta Td s + 1) (mu R - Y) ]      # eq. (21)

Discretisation for a sample time h (all states in output units, so retuning is bumpless):

* proportional:  P_k = Kp (lam r_k - y_k)
* derivative, backward Euler on the filter Td s/(Tf s + 1), Tf = eta Td::

      D_k = Tf/(Tf + h) D_{k-1} + Kp Td/(Tf + h) [(mu r_k - y_k) - (mu r_{k-1} - y_{k-1})]

  Backward Euler maps the filter pole to Tf/(Tf + h), inside (0, 1) for every h > 0, so the
  derivative is stable and never rings, whatever the sample time; forward Euler is unstable for
  h > 2 Tf, and Tustin's pole (2Tf - h)/(2Tf + h) turns negative for h > 2 Tf, which makes the
  derivative alternate sign on noise (with eta = 0.05 and h = 1 s that happens for Td < 10 s).
* integral with back-calculation (Astrom & Hagglund; control_toolbox's
  ``i_term += dt (ki e + (u_sat - u)/T_t)``), forward Euler::

      I_{k+1} = I_k + h [ Kp/Ti (r_k - y_k) + Kb (u_k - v_k) ]

  where v_k = P_k + I_k + D_k is the unclipped output and u_k the output actually applied
  downstream: by default the PID's own clipped output, or what the caller reports through
  :meth:`TwoDofPid.set_applied` (a saturated inner loop, a fault, another branch).

References
----------
Garrido-Lopez et al., Sensors 2025, 25(21), 6689, eq. (21) and Tables 6 and 8.
K. J. Astrom, T. Hagglund, Advanced PID Control, ISA 2006, sections 3.5 (windup) and 13.4.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

from ..arrays import all_finite, clip, where
from ..errors import is_finite_number, require

_OWNER = 'PidParams'


@dataclass(frozen=True)
class PidParams:
    """Gains and limits of one 2-DOF PID (SI units: seconds).

    Parameters
    ----------
    kp : float
        Proportional gain K_p (output units per measurement unit), > 0.
    ti_s : float
        Integral time T_i in seconds, > 0 (``math.inf`` disables the integral action).
    td_s : float
        Derivative time T_d in seconds, >= 0 (0 disables the derivative action).
    lam : float
        Setpoint weight lambda of the proportional term, in [0, 1].
    mu : float
        Setpoint weight mu of the derivative term, in [0, 1] (0: no derivative kick).
    eta : float
        Derivative filter ratio eta (filter time constant eta*T_d), in (0, 1].
    kb_per_s : float
        Back-calculation gain K_b = 1/T_t in 1/s, >= 0 (0 disables anti-windup).
    u_min, u_max : float
        Output limits, u_min < u_max.

    Examples
    --------
    >>> PidParams(kp=2.0, ti_s=60.0, td_s=0.0).ki_per_s
    0.03333333333333333
    """

    kp: float
    ti_s: float
    td_s: float
    lam: float = 1.0
    mu: float = 0.0
    eta: float = 0.1
    kb_per_s: float = 0.0
    u_min: float = -math.inf
    u_max: float = math.inf

    def __post_init__(self) -> None:
        require(is_finite_number(self.kp) and self.kp > 0, _OWNER, 'kp', self.kp, 'a finite number > 0')
        require(isinstance(self.ti_s, (int, float)) and not math.isnan(self.ti_s)
                and self.ti_s > 0, _OWNER, 'ti_s', self.ti_s, '> 0 s (inf disables integral)')
        require(is_finite_number(self.td_s) and self.td_s >= 0, _OWNER, 'td_s', self.td_s,
                'a finite number >= 0 s')
        require(is_finite_number(self.lam) and 0 <= self.lam <= 1, _OWNER, 'lam', self.lam, 'in [0, 1]')
        require(is_finite_number(self.mu) and 0 <= self.mu <= 1, _OWNER, 'mu', self.mu, 'in [0, 1]')
        require(is_finite_number(self.eta) and 0 < self.eta <= 1, _OWNER, 'eta', self.eta, 'in (0, 1]')
        require(is_finite_number(self.kb_per_s) and self.kb_per_s >= 0, _OWNER, 'kb_per_s',
                self.kb_per_s, 'a finite number >= 0 1/s')
        require(not math.isnan(self.u_min) and not math.isnan(self.u_max)
                and self.u_min < self.u_max, _OWNER, 'u_min', (self.u_min, self.u_max),
                'below u_max (limits as (u_min, u_max))')

    @property
    def ki_per_s(self) -> float:
        """Integral gain K_p/T_i in output units per (measurement unit * s)."""
        return self.kp / self.ti_s

    def with_changes(self, **changes) -> 'PidParams':
        """A validated copy with some fields changed (the old object is untouched)."""
        return replace(self, **changes)


@dataclass(frozen=True)
class PidTerms:
    """One sample of a :class:`TwoDofPid`, for introspection (output units)."""

    reference: float
    measurement: float
    p: float
    i: float
    d: float
    unclipped: float
    output: float

    @property
    def saturated(self) -> bool:
        return self.output != self.unclipped


class TwoDofPid:
    """Discrete 2-DOF PID of eq. (21); see the module docstring for the difference equations.

    Call :meth:`update` once per sample; report the output that was really applied with
    :meth:`set_applied` when it differs from the returned one (before the next update).

    Examples
    --------
    A pure P+I controller, Kp = 2, Ti = 10 s, h = 1 s, on a constant error of 1:

    >>> pid = TwoDofPid(PidParams(kp=2.0, ti_s=10.0, td_s=0.0))
    >>> [round(pid.update(1.0, 0.0, 1.0), 12) for _ in range(3)]
    [2.0, 2.2, 2.4]
    """

    __slots__ = ('_p', '_h', '_cd_keep', '_cd_gain', '_i', '_d', '_ed_prev', '_e_prev', '_v',
                 '_u', '_applied', '_r', '_y', '_pterm', '_started')

    def __init__(self, params: PidParams) -> None:
        self._p = params
        self._h = math.nan
        self._started = False
        self._i = 0.0
        self._d = 0.0
        self._ed_prev = 0.0
        self._e_prev = 0.0
        self._v = 0.0
        self._u = 0.0
        self._applied = 0.0
        self._r = 0.0
        self._y = 0.0
        self._pterm = 0.0

    @property
    def params(self) -> PidParams:
        return self._p

    def _coefficients(self, dt_s: float) -> None:
        if not (dt_s > 0 and math.isfinite(dt_s)):
            raise ValueError(f'TwoDofPid.update: dt_s = {dt_s!r}: the sample time must be > 0 s')
        p = self._p
        tf = p.eta * p.td_s
        if p.td_s > 0:
            self._cd_keep = tf / (tf + dt_s)
            self._cd_gain = p.kp * p.td_s / (tf + dt_s)
        else:
            self._cd_keep = 0.0
            self._cd_gain = 0.0
        self._h = dt_s

    def update(self, reference: float, measurement: float, dt_s: float) -> float:
        """Advance one sample and return the clipped output u_k.

        ``reference`` and ``measurement`` must be finite (the loops check this first).
        """
        if dt_s != self._h:
            self._coefficients(dt_s)
        p = self._p
        ed = p.mu * reference - measurement
        if self._started:
            # Integral of the previous sample, with back-calculation on the applied output.
            # x = x + ..., never x += ...: with arrays (a batch) += would write into an array
            # another state may share
            self._i = self._i + dt_s * (p.kp / p.ti_s * self._e_prev
                                        + p.kb_per_s * (self._applied - self._v))
            self._d = self._cd_keep * self._d + self._cd_gain * (ed - self._ed_prev)
        else:
            self._d = 0.0  # first sample: no derivative kick from an unknown past
            self._started = True
        pterm = p.kp * (p.lam * reference - measurement)
        v = pterm + self._i + self._d
        u = clip(v, p.u_min, p.u_max)
        self._ed_prev = ed
        self._e_prev = reference - measurement
        self._r = reference
        self._y = measurement
        self._pterm = pterm
        self._v = v
        self._u = u
        self._applied = u
        return u

    def set_applied(self, applied: float) -> None:
        """Report the output really applied at the last sample (drives the back-calculation)."""
        if not all_finite(applied):
            raise ValueError(f'TwoDofPid.set_applied: applied = {applied!r} is not finite')
        self._applied = applied

    def reset(self, output: float, reference: float, measurement: float, where_=None) -> None:
        """Bumpless (re-)initialisation: the next update continues from ``output``.

        The integral is set so that P + I equals ``output`` at (reference, measurement), the
        filtered derivative is cleared and no integral increment is pending. Called every sample
        by an inactive branch so that it tracks the applied output. ``where_`` (a bool, or a
        boolean array for a batch) limits the reset to those scenarios; it sets every state
        :meth:`update` reads, so an update followed by a reset equals the reset alone.
        """
        if where_ is False:
            return
        p = self._p
        pterm = p.kp * (p.lam * reference - measurement)
        new = (pterm, output - pterm, 0.0, p.mu * reference - measurement, 0.0, reference,
               measurement, output, output, output)
        if where_ is None or where_ is True:
            (self._pterm, self._i, self._d, self._ed_prev, self._e_prev, self._r, self._y,
             self._v, self._u, self._applied) = new
        else:
            old = (self._pterm, self._i, self._d, self._ed_prev, self._e_prev, self._r, self._y,
                   self._v, self._u, self._applied)
            (self._pterm, self._i, self._d, self._ed_prev, self._e_prev, self._r, self._y,
             self._v, self._u, self._applied) = (where(where_, n, o) for n, o in zip(new, old))
        self._started = True

    def retune(self, params: PidParams) -> None:
        """Replace the parameters without a bump in the output.

        The integral absorbs the change of the proportional term at the last (r, y), so the
        output the new law gives for the last inputs equals the last output; the filtered
        derivative state (output units) carries over.
        """
        if self._started:
            new_p = params.kp * (params.lam * self._r - self._y)
            self._i = self._i + (self._pterm - new_p)
            self._pterm = new_p
            self._ed_prev = params.mu * self._r - self._y
        self._p = params
        self._h = math.nan  # recompute the discretisation on the next update

    @property
    def unclipped(self):
        """The last unclipped output v_k."""
        return self._v

    @property
    def applied(self):
        """The last applied output (the clipped one unless :meth:`set_applied` said otherwise)."""
        return self._applied

    @property
    def terms(self) -> PidTerms:
        """The last sample's reference, measurement, P, I, D, unclipped and applied output."""
        return PidTerms(self._r, self._y, self._pterm, self._i, self._d, self._v, self._applied)

