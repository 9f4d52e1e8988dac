"""PID tuning rules for kappa e^(-theta s)/(T s + 1): Table 3 and the MDPM of Table 4.

Times are in whatever unit the model is given in (the paper and Table 6 use minutes); K_p is in
the inverse of the model's gain unit. :func:`tune_all` gives Table 6 from Table 5.

References
----------
Ziegler, Nichols (1942), Trans. ASME 64, 759-768 (open-loop reaction-curve rule).
Cohen, Coon (1953), Trans. ASME 75, 827-834.
Chien, Hrones, Reswick (1952), Trans. ASME 74, 175-185 (0 % overshoot, set-point response).
Astrom, Hagglund (2006), Advanced PID Control, ISA, section 7.6 (AMIGO, PID).
Skogestad (2003), J. Process Control 13, 291-309 (SIMC, series PID converted to parallel with
tau_c = theta; Ti = min(T + theta/2, 8 theta) as in Table 3).
Viteckova, Vitecek (2010), multiple dominant pole method for 2-DOF PID, as reconstructed in
the paper's section 2.6 (a quadruple real dominant closed-loop pole, Table 4).
"""
from __future__ import annotations

import math
from ..control.cascade import LoopTuning
from ..errors import require

METHODS = ('ZN', 'CC', 'CHR', 'AMIGO', 'SIMC', 'MDPM')

# Table 6's auxiliary defaults for the initial settings.
DEFAULT_LAMBDA = 0.7
DEFAULT_MU = 0.0
DEFAULT_ETA = 0.05
DEFAULT_NU = 0.5


def _check(kappa: float, T: float, theta: float) -> None:
    require(math.isfinite(kappa) and kappa != 0, 'FOPDT', 'kappa', kappa, 'finite and non-zero')
    require(math.isfinite(T) and T > 0, 'FOPDT', 'T', T, 'a time constant > 0')
    require(math.isfinite(theta) and theta > 0, 'FOPDT', 'theta', theta, 'a dead time > 0')


def ziegler_nichols(kappa: float, T: float, theta: float) -> tuple[float, float, float]:
    """Table 3, ZN: Kp = 1.2 T/(kappa theta), Ti = 2 theta, Td = theta/2."""
    _check(kappa, T, theta)
    return 1.2 * T / (kappa * theta), 2.0 * theta, 0.5 * theta


def cohen_coon(kappa: float, T: float, theta: float) -> tuple[float, float, float]:
    """Table 3, CC: Kp = T/(kappa theta) (4/3 + theta/(4T)),
    Ti = theta (32 + 6 theta/T)/(13 + 8 theta/T), Td = 4 theta/(11 + 2 theta/T)."""
    _check(kappa, T, theta)
    r = theta / T
    return (T / (kappa * theta) * (4.0 / 3.0 + r / 4.0), theta * (32 + 6 * r) / (13 + 8 * r),
            4 * theta / (11 + 2 * r))


def chien_hrones_reswick(kappa: float, T: float, theta: float) -> tuple[float, float, float]:
    """Table 3, CHR: Kp = 0.6 T/(kappa theta), Ti = T, Td = theta/2."""
    _check(kappa, T, theta)
    return 0.6 * T / (kappa * theta), T, 0.5 * theta


def amigo(kappa: float, T: float, theta: float) -> tuple[float, float, float]:
    """Table 3, AMIGO: Kp = (0.2 + 0.45 T/theta)/kappa, Ti = theta (0.4 theta + 0.8 T)/(theta + 0.1 T),
    Td = 0.5 T theta/(0.3 theta + T)."""
    _check(kappa, T, theta)
    return ((0.2 + 0.45 * T / theta) / kappa, theta * (0.4 * theta + 0.8 * T) / (theta + 0.1 * T),
            0.5 * T * theta / (0.3 * theta + T))


def simc(kappa: float, T: float, theta: float) -> tuple[float, float, float]:
    """Table 3, SIMC: Kp = (2T + theta)/(4 theta kappa), Ti = min(T + theta/2, 8 theta),
    Td = T theta/(2T + theta)."""
    _check(kappa, T, theta)
    return ((2 * T + theta) / (4 * theta * kappa), min(T + theta / 2, 8 * theta),
            T * theta / (2 * T + theta))


def mdpm(kappa: float, T: float, theta: float) -> tuple[float, float, float, float, float, float]:
    """Table 4, multiple dominant pole method: (Kp, Ti, Td, lambda, mu, s*).

    The closed loop of a parallel PID with kappa e^(-theta s)/(T s + 1) gets a quadruple real
    dominant root s* = -3/theta - 1/(2T) + sqrt(3/theta^2 + 1/(4 T^2)); with
    N = theta^2 T s*^3 + theta (3T + theta) s*^2 + theta s* - 1::

        Kp = N e^(theta s*)/kappa,  Ti = -2N/(theta s*^3 (theta T s* + 2T + theta)),
        Td = -(theta^2 T s*^2 + theta (4T + theta) s* + 2 theta + 2T)/(2N),
        lambda = min(-2/(Ti s*), 1),  mu = min(1/(Ti Td s*^2), 1)

    (the set-point weights put a double zero of the set-point path at s*).
    """
    _check(kappa, T, theta)
    s = -3.0 / theta - 1.0 / (2 * T) + math.sqrt(3.0 / theta ** 2 + 1.0 / (4 * T * T))
    n = theta ** 2 * T * s ** 3 + theta * (3 * T + theta) * s ** 2 + theta * s - 1.0
    kp = n * math.exp(theta * s) / kappa
    ti = -2.0 * n / (theta * s ** 3 * (theta * T * s + 2 * T + theta))
    td = -(theta ** 2 * T * s * s + theta * (4 * T + theta) * s + 2 * theta + 2 * T) / (2 * n)
    lam = min(-2.0 / (ti * s), 1.0)
    mu = min(1.0 / (ti * td * s * s), 1.0)
    return kp, ti, td, lam, mu, s


RULES = {'ZN': ziegler_nichols, 'CC': cohen_coon, 'CHR': chien_hrones_reswick, 'AMIGO': amigo,
         'SIMC': simc}


def tune(kappa: float, T: float, theta: float, unit_s: float = 60.0) -> dict[str, LoopTuning]:
    """Table 6 for one loop: every method with the paper's auxiliary defaults, for a model whose
    times are in a unit of ``unit_s`` seconds (the paper's minutes by default); the settings are
    :class:`LoopTuning` (SI; ``LoopTuning.in_unit(60)`` gives Table 6's numbers).

    K_b = 1/sqrt(Ti Td) of the (unrounded) MDPM set for every method, as in Table 6.
    """
    kp, ti, td, lam, mu, _ = mdpm(kappa, T, theta)
    kb = 1.0 / math.sqrt(ti * td)
    out = {}
    for name, rule in RULES.items():
        k, i, d = rule(kappa, T, theta)
        out[name] = LoopTuning.from_unit(unit_s, abs(k), i, d, DEFAULT_LAMBDA, DEFAULT_MU,
                                         DEFAULT_ETA, kb, DEFAULT_NU)
    out['MDPM'] = LoopTuning.from_unit(unit_s, abs(kp), ti, td, lam, mu, DEFAULT_ETA, kb,
                                       DEFAULT_NU)
    return out


def tune_all(models_min: dict) -> dict[str, dict[str, LoopTuning]]:
    """Table 6 from Table 5: {'C_T', 'C_Dh', 'C_Dc'} -> method -> LoopTuning (tuned in minutes).

    ``models_min`` maps 'G_T', 'G_Dh', 'G_Dc' to FopdtModel (converted to minutes here).
    """
    loops = {'C_T': 'G_T', 'C_Dh': 'G_Dh', 'C_Dc': 'G_Dc'}
    return {loop: tune(models_min[m].gain, models_min[m].tau_min, models_min[m].dead_time_min)
            for loop, m in loops.items()}
