"""The one duty policy: what reaches an actuator for a commanded duty.

Duty is a signed fraction of full PWM, + heats. A non-finite command is a fault and becomes 0
(an actuator never receives NaN); a finite one is clipped to [-1, 1] (the H-bridge cannot do
more). Every place that hands a duty on (the face loop, the simulated plants, ``plant_sim``,
``hardware_interface``, the serial codec, the device plant) calls :func:`safe_duty` or
:func:`check_duty`, so the policy is written once (``docs/controller.md``, "Bad numbers").

>>> safe_duty(0.4), safe_duty(1.7), safe_duty(float('nan'))
(0.4, 1.0, 0.0)
>>> check_duty(-3.0)
(-1.0, 'duty -3.0 outside [-1, 1]: clipped')
>>> check_duty(0.25)
(0.25, '')
"""
from __future__ import annotations

import math

import numpy as np


def safe_duty(duty):
    """The duty an actuator applies: non-finite -> 0, else clipped to [-1, 1]. Scalars give a
    float; arrays (one duty per scenario of a batch) an array."""
    if isinstance(duty, (float, int)):
        if not math.isfinite(duty):
            return 0.0
        return min(max(float(duty), -1.0), 1.0)
    return np.clip(np.where(np.isfinite(duty), duty, 0.0), -1.0, 1.0)


def check_duty(duty: float) -> tuple[float, str]:
    """:func:`safe_duty` of a scalar, and why it changed the command ('' when it did not): for
    the diagnostics of a node that receives duties from other processes."""
    out = safe_duty(duty)
    if not math.isfinite(duty):
        return out, f'duty {duty!r} not finite: 0 applied'
    if out != duty:
        return out, f'duty {duty!r} outside [-1, 1]: clipped'
    return out, ''
