"""Chamber plant models: identified switched FOPDT (Table 5), nonlinear physics (eqs 12-16)."""
# what a plant applies for a commanded duty: the one duty policy (non-finite -> 0, clipped)
from ..control.duty import safe_duty as clamp_duty  # noqa: F401
