"""Exact zero-order-hold discretisation of the chamber's FOPDT chains with fractional delays.

The identified chamber of Table 5 is three FOPDTs: duty -> face (heating G_Dh, cooling G_Dc)
and face -> air (G_T). For a linear program over a trace the switched face model is written as
the superposition of a heating and a cooling contribution (``docs/tracking.md``)::

    face = T_amb + f_h + f_c,   tau_h f_h' = -f_h + Omega_h d_h(t - L_h)
                                tau_c f_c' = -f_c - Omega_c d_c(t - L_c)
    air  = T_amb + a_h + a_c,   a_b = Gamma/(tau_T s + 1) e^(-L_T s) f_b    (eq. 19)

A dead time commutes with a linear block, so each air contribution is the two-state chain
``tau_b z' = -z + Omega_b u_b(t - L_b - L_T)``, ``tau_T a' = -a + Gamma z`` driven by the duty
delayed by ``L_b + L_T``. Each chain is discretised exactly for a duty held over each grid step
h (Astrom & Wittenmark, Computer-Controlled Systems, sec. 2.3, "systems with time delay"):
with the delay theta = N h + f, 0 <= f < h::

    x[k+1] = Phi x[k] + G0 u[k - N] + G1 u[k - N - 1]
    Phi = e^(A h),  G0 = int_0^(h-f) e^(A s) ds B,  G1 = e^(A (h-f)) int_0^f e^(A s) ds B

so ``G0 + G1 = int_0^h e^(A s) ds B`` (the delay-free ZOH input matrix).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from ..fopdt import FopdtModel


@dataclass(frozen=True)
class DelayedChain:
    """One discretised chain: ``x[k+1] = phi x[k] + g0 u[k-n] + g1 u[k-n-1]``, output c x."""

    phi: np.ndarray        # (m, m)
    g0: np.ndarray         # (m,)
    g1: np.ndarray         # (m,)
    c: np.ndarray          # (m,) output row
    n: int                 # whole steps of delay
    dc_gain: float         # steady output per unit input

    @property
    def order(self) -> int:
        return self.phi.shape[0]


def _zoh_integral(a: np.ndarray, b: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """(e^(A t), int_0^t e^(A s) ds B) from the exponential of the augmented matrix."""
    m = a.shape[0]
    aug = np.zeros((m + 1, m + 1))
    aug[:m, :m] = a * t
    aug[:m, m] = b * t
    e = expm(aug)
    return e[:m, :m], e[:m, m]


def discretise(a: np.ndarray, b: np.ndarray, c: np.ndarray, delay_s: float,
               step_s: float) -> DelayedChain:
    """Exact ZOH discretisation of ``x' = A x + B u(t - delay_s)``, ``y = c x``."""
    a = np.atleast_2d(np.asarray(a, dtype=float))
    b = np.asarray(b, dtype=float).ravel()
    n = int(math.floor(delay_s / step_s + 1e-12))
    f = delay_s - n * step_s
    if f < 1e-9 * step_s:
        f = 0.0
    phi, _ = _zoh_integral(a, b, step_s)
    e_late, g0 = _zoh_integral(a, b, step_s - f)
    _, early = _zoh_integral(a, b, f) if f > 0 else (None, np.zeros_like(b))
    g1 = e_late @ early
    c = np.asarray(c, dtype=float).ravel()
    dc = float(-c @ np.linalg.solve(a, b))
    return DelayedChain(phi, g0, g1, c, n, dc)


def face_chain(model: FopdtModel, sign: float, step_s: float) -> DelayedChain:
    """Face contribution of one polarity: ``tau f' = -f + sign * Omega u(t - L)``."""
    tau = model.tau_s
    return discretise(np.array([[-1.0 / tau]]), np.array([sign * model.gain / tau]),
                      np.array([1.0]), model.dead_time_s, step_s)


def air_chain(face: FopdtModel, air: FopdtModel, sign: float, step_s: float) -> DelayedChain:
    """Air contribution of one polarity: the face chain then G_T, delay L_face + L_T."""
    tf, ta = face.tau_s, air.tau_s
    a = np.array([[-1.0 / tf, 0.0], [air.gain / ta, -1.0 / ta]])
    b = np.array([sign * face.gain / tf, 0.0])
    return discretise(a, b, np.array([0.0, 1.0]), face.dead_time_s + air.dead_time_s, step_s)
