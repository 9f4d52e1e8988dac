"""ROS parameters of the loops: declared with descriptors, retuned at run time without a bump.

Gains use SI units with the unit in the name (``ti_s``, ``kb_per_s``); defaults come from the
named set of ``config/controllers.yaml`` (parameter ``controller_set``, Table 8 by default), so a
params file only needs what differs. A ``ros2 param set`` of a gain builds the new
:class:`LoopTuning` first; if the core refuses it (e.g. ``ti_s <= 0``) the change is refused with
the core's reason and nothing changes, otherwise the loop is retuned bumplessly.

``controller_set`` at run time switches the loop to the gains of that set, bumplessly, in one
parameter change: the gain parameters (those of ``TUNING_FIELDS``; not ``neutral_face_c`` or
``sync_timeout_s``) take the set's values (``ros2 param get`` shows them), and
gains given in the same request win over the set's. A set whose read-only values (sample time,
models, limits) differ from the running set's is refused with the first difference (restart the
node to change those); an unknown set is refused with the list of sets.
"""
from __future__ import annotations

from rcl_interfaces.msg import SetParametersResult

from ..core.control import LoopTuning
from ..core.control.plausibility import PlausibilityParams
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


# the measurement's plausibility checks (core/control/plausibility.py): read-only, set at start
# (ROS name = PlausibilityParams field, description, lo, hi)
PLAUSIBILITY_FIELDS = (
    ('stuck_after_s', 'a reading repeated bit for bit for longer than this is stuck: fault, '
     'zero output until it changes, s (0: no check)', 0.0, 86400.0),
    ('max_rate_c_per_s', 'a reading further from the last valid one than this rate allows is '
     'rejected as a fault sample, degC/s (0: no check)', 0.0, 1000.0),
)


def plausibility_params(p: PlausibilityParams, what: str) -> list[Param]:
    return [Param(name, float(getattr(p, name)), f'{what}: {desc}', lo, hi, read_only=True)
            for name, desc, lo, hi in PLAUSIBILITY_FIELDS]


def plausibility_from(values: dict) -> PlausibilityParams:
    return PlausibilityParams(*(float(values[name]) for name, *_ in PLAUSIBILITY_FIELDS))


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


def loop_specs(names, controller_set: str) -> list[Param]:
    """Every declared parameter of the loop whose tunable ``names`` these are (``heating.kp``:
    face_loop, ``kp``: air_loop), with the defaults of ``controller_set``."""
    if 'heating.kp' in names:
        from .face_loop import face_params
        return face_params(controller_set)
    from .air_loop import air_params
    return air_params(controller_set)


class Retuner:
    """The on-set-parameters callback of a loop node.

    ``apply(values)`` receives every current value with the requested changes merged in; it must
    raise (ValueError / PeltierChamberError) to refuse, or apply the change. ``specs(set)`` gives
    the loop's parameters with the defaults of a controller set (default :func:`loop_specs`): a
    change of ``controller_set`` becomes the change of every gain to that set's values.
    """

    def __init__(self, node, names: list[str], apply, specs=None) -> None:
        self._node = node
        self._names = list(names)
        self._apply = apply
        self._specs = specs or (lambda cset: loop_specs(self._names, cset))
        node.add_pre_set_parameters_callback(self.expand)
        node.add_on_set_parameters_callback(self)

    def expand(self, params):
        """Pre-set callback: ``controller_set`` brings the set's gains along (gains named in the
        same request keep their requested values). A set that cannot be applied passes through
        unexpanded, and :meth:`__call__` refuses it with the reason."""
        from rclpy.parameter import Parameter
        new = [p for p in params if p.name == 'controller_set']
        if not new:
            return params
        try:
            gains = self._set_gains(new[-1].value)
        except (PeltierChamberError, ValueError, TypeError):
            return params
        given = {p.name for p in params}
        return list(params) + [Parameter(n, value=v) for n, v in gains.items() if n not in given]

    def _set_gains(self, cset) -> dict:
        """The tunable values of set ``cset``; raises when the set cannot be switched to."""
        if not isinstance(cset, str):
            raise TypeError(f'controller_set = {cset!r}: the name of a set')
        node = self._node
        running = node.get_parameter('controller_set').value
        new = {p.name: p for p in self._specs(cset)}
        old = {p.name: p for p in self._specs(running)}
        for name, p in new.items():
            if p.read_only and name in old and old[name].default != p.default:
                raise PeltierChamberError(
                    f'controller_set {cset!r}: its {name} = {p.default!r} differs from '
                    f'{old[name].default!r} of the running set {running!r}, and {name} is '
                    f'read-only: restart the node with controller_set:={cset}')
        gains = {name for name, *_ in TUNING_FIELDS}
        return {n: p.default for n, p in new.items()
                if n in self._names and n.rsplit('.', 1)[-1] in gains}

    def __call__(self, params) -> SetParametersResult:
        sets = [p.value for p in params if p.name == 'controller_set']
        if sets:
            try:
                self._set_gains(sets[-1])
            except (PeltierChamberError, ValueError, TypeError) as exc:
                self._node.get_logger().warning(f'controller_set change refused: {exc}')
                return SetParametersResult(successful=False, reason=str(exc))
        changes = {p.name: p.value for p in params if p.name in self._names}
        if not changes:
            if sets:
                self._node.get_logger().info(f'controller_set {sets[-1]!r}: same gains')
            return SetParametersResult(successful=True)
        values = {n: self._node.get_parameter(n).value for n in self._names}
        values.update(changes)
        try:
            self._apply(values, changes)
        except (PeltierChamberError, ValueError, TypeError) as exc:
            self._node.get_logger().warning(f'parameter change {changes} refused: {exc}')
            return SetParametersResult(successful=False, reason=str(exc))
        what = f'controller_set {sets[-1]!r}: ' if sets else ''
        self._node.get_logger().info(f'{what}retuned: {changes}')
        return SetParametersResult(successful=True)
