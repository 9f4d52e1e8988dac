"""Table 7: every candidate tuning simulated on the paper's two step tests.

Table 7 was computed with the loops *without* their Smith predictors: the classic rules tune a
PID for the FOPDT model with the dead time in their formulas, and the table's figures come out
that way (e.g. Cohen-Coon's ITAE: 29,733 without the predictors and the measurement filter,
29,363 printed, 12,761 with the predictors; ZN, CC and MDPM's printed ITAE of about 30,000 are
the oscillation the predictor removes). ``peltier-chamber compare`` therefore runs the sets with
``smith_predictor=False`` and the controller's own measurement filter; ``--smith`` runs the full
cascade.

Heating: air reference +40 degC from the ambient rest state; cooling: -10 degC; 2 h each at a 1 s
sample time, on the identified switched-FOPDT plant of Table 5 (or on the nonlinear plant). The
indices (eqs 23-26) are summed over the two tests, time in minutes; TV is the sum of |delta duty|
with duty in percent (eq. 26 on the actuator). ``tv_face_ref`` is the same sum on the outer
loop's output, the face reference in degC: Table 7's TV does not say which control signal it
sums, and the two rank the sets differently (on this plant CHR has the lowest TV only on the
face reference; SIMC has it on the duty).
"""
from __future__ import annotations

import numpy as np

from ..control.cascade import CascadeParams
from ..engine import TrialConfig, TrialResult, simulate
from ..metrics import performance_indices
from ..plant.sensors import SensorParams
from ..profiles import Profile

STEP_TESTS_C = (('heating', 40.0), ('cooling', -10.0))
TEST_DURATION_S = 2 * 3600.0

# Table 7 (initial tunings) and section 3.4's final indices (Table 8 set), for side-by-side.
PAPER_TABLE7 = {
    'ZN': {'ise': 24041.48, 'iae': 1215.30, 'itae': 31680.38, 'tv': 3462.21},
    'CC': {'ise': 23895.09, 'iae': 1184.06, 'itae': 29363.43, 'tv': 3875.00},
    'CHR': {'ise': 28697.20, 'iae': 1492.31, 'itae': 37997.72, 'tv': 820.81},
    'AMIGO': {'ise': 23484.53, 'iae': 1040.11, 'itae': 17875.05, 'tv': 1213.74},
    'SIMC': {'ise': 23583.20, 'iae': 979.87, 'itae': 13136.75, 'tv': 851.85},
    'MDPM': {'ise': 23983.11, 'iae': 1200.79, 'itae': 31059.62, 'tv': 6190.95},
    'FINAL': {'ise': 22148.04, 'iae': 921.33, 'itae': 12128.27, 'tv': 314.52},
}


def step_test(params: CascadeParams, plant: str, step_c: float, ambient_c: float = 20.0,
              duration_s: float = TEST_DURATION_S) -> TrialResult:
    """One closed-loop, noise-free step of the air reference from rest at ambient, on the
    paper's pure cascade (no preview: Table 7 compares the feedback tunings)."""
    ref = ambient_c + step_c
    profile = Profile(np.array([0.0, duration_s]), np.array([ref, ref]), 'step test')
    exact = SensorParams()
    return simulate(TrialConfig(profile, plant=plant, ambient_c=ambient_c, air_sensor=exact,
                                face_sensor=exact, duration_s=duration_s - params.air.dt_s,
                                initial_air_c=ambient_c, preview=False), params)


def indices_for(params: CascadeParams, plant: str = 'fopdt') -> dict[str, float]:
    """Table 7's indices for one parameter set, summed over the heating and cooling tests."""
    total = dict.fromkeys(('ise', 'iae', 'itae', 'tv', 'tv_face_ref'), 0.0)
    for _, step_c in STEP_TESTS_C:
        r = step_test(params, plant, step_c)
        idx = performance_indices(r.t_s, r.air_measured_c, r.reference_c, 100.0 * r.duty)
        idx['tv_face_ref'] = performance_indices(r.t_s, r.air_measured_c, r.reference_c,
                                                 r.face_reference_c)['tv']
        for k in total:
            total[k] += idx[k]
    return total
