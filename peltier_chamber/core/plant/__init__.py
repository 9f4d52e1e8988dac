"""Chamber plant models: identified switched FOPDT (Table 5), nonlinear physics (eqs 12-16)."""
import math

import numpy as np


def clamp_duty(duty: float) -> float:
    """What a plant applies for a commanded duty: a non-finite one counts as 0, the rest is
    clipped to [-1, 1] (the H-bridge cannot do more). Arrays: one duty per scenario."""
    if isinstance(duty, (float, int)):
        if not math.isfinite(duty):
            return 0.0
        return min(max(duty, -1.0), 1.0)
    return np.clip(np.where(np.isfinite(duty), duty, 0.0), -1.0, 1.0)
