"""ROS parameters of the loops: declared with descriptors, retuned at run time without a bump.

Gains use SI units with the unit in the name (``ti_s``, ``kb_per_s``); defaults come from the
named set of ``config/controllers.yaml`` (parameter ``controller_set``, Table 8 by default), so a
params file only needs what differs. A ``ros2 param set`` of a gain builds the new
:class:`LoopTuning` first; if the core refuses it (e.g. ``ti_s <= 0``) the change is refused with
the core's reason and nothing changes, otherwise the loop is retuned bumplessly.
"""
from __future__ import annotations

from rcl_interfaces.msg import SetParametersResult

from ..core.control import LoopTuning
from ..core.errors import PeltierChamberError
from ..core.fopdt import FopdtModel
from .common import Param

# (ROS name, LoopTuning field, description, lo, hi)
TUNING_FIELDS = (
    ('kp', 'kp', 'proportional gain K_p (eq. 21)', 0.0, 1e4),
    ('ti_s', 'ti_s', 'integral time T_i, s', 1e-3, 1e6),
    ('td_s', 'td_s', 'derivative time T_d, s (0: no D)', 0.0, 1e6),
    ('lambda', 'lam', 'setpoint weight of P, lambda in [0, 1]', 0.0, 1.0),
    ('mu', 'mu', 'setpoint weight of D, mu in [0, 1]', 0.0, 1.0),
    ('eta', 'eta', 'derivative filter ratio eta (filter time eta*T_d)', 1e-4, 10.0),
    ('kb_per_s', 'kb_per_s', 'back-calculation anti-windup gain K_b, 1/s', 0.0, 100.0),
    ('nu', 'nu', 'Smith predictor filter ratio nu (F = 1/(nu*theta*s + 1), eq. 22)', 1e-3, 100.0),
)
MODEL_FIELDS = (
    ('gain', 'gain of the FOPDT model (Table 5)', -1e4, 1e4),
    ('tau_s', 'time constant of the FOPDT model, s', 1e-3, 1e7),
    ('dead_time_s', 'dead time of the FOPDT model, s', 0.0, 1e5),
)


def tuning_params(prefix: str, tuning: LoopTuning, what: str) -> list[Param]:
    return [Param(prefix + name, float(getattr(tuning, attr)), f'{what}: {desc}', lo, hi)
            for name, attr, desc, lo, hi in TUNING_FIELDS]


def model_params(prefix: str, model: FopdtModel, what: str) -> list[Param]:
    return [Param(prefix + name, float(getattr(model, name)), f'{what}: {desc}', lo, hi,
                  read_only=True) for name, desc, lo, hi in MODEL_FIELDS]


def tuning_from(values: dict, prefix: str) -> LoopTuning:
    return LoopTuning(**{attr: float(values[prefix + name])
                         for name, attr, *_ in TUNING_FIELDS})


def model_from(values: dict, prefix: str) -> FopdtModel:
    return FopdtModel(*(float(values[prefix + name]) for name, *_ in MODEL_FIELDS))


class Retuner:
    """The on-set-parameters callback of a loop node.

    ``apply(values)`` receives every current value with the requested changes merged in; it must
    raise (ValueError / PeltierChamberError) to refuse, or apply the change.
    """

    def __init__(self, node, names: list[str], apply) -> None:
        self._node = node
        self._names = names
        self._apply = apply
        node.add_on_set_parameters_callback(self)

    def __call__(self, params) -> SetParametersResult:
        changes = {p.name: p.value for p in params if p.name in self._names}
        if not changes:
            return SetParametersResult(successful=True)
        values = {n: self._node.get_parameter(n).value for n in self._names}
        values.update(changes)
        try:
            self._apply(values, changes)
        except (PeltierChamberError, ValueError, TypeError) as exc:
            self._node.get_logger().warning(f'parameter change {changes} refused: {exc}')
            return SetParametersResult(successful=False, reason=str(exc))
        self._node.get_logger().info(f'retuned: {changes}')
        return SetParametersResult(successful=True)
