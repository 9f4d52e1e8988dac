"""``air_loop``: the outer loop C_T (:class:`~peltier_chamber.core.control.AirLoop`).

Subscribes ``reference``, ``air_temperature`` (the trigger: one computation per air sample),
``cell_temperature`` and the inner loop's ``face_loop/state`` (its saturation flag of the
previous sample, for the back-calculation from the face temperature actually reached);
publishes ``cell_reference`` stamped with the air sample's time and ``~/state``
(peltier_chamber_msgs/LoopState).

With ``preview`` (``docs/tracking.md``) it also awaits the player's ``reference_preview`` of
each sample and runs the :class:`~peltier_chamber.core.control.preview.PreviewAirLoop`: the same
AirLoop around the model-inverse feedforward, as the offline engine does.
"""
from __future__ import annotations

import math
from dataclasses import replace

from sensor_msgs.msg import Temperature

from peltier_chamber_msgs.msg import LoopState

from ..core.config import cascade_params
from ..core.control import AirLoop, AirLoopParams
from ..core.control.preview import PreviewAirLoop, PreviewFeedforward, PreviewParams
from ..core.trial_spec import DEFAULT
from .common import DATA_QOS, Param, declare, spin_node
from .topics import temperature_msg
from .loop_node import GATE_PARAMS, LoopNode
from .ready import ReadyAnnouncer
from .loop_params import (Retuner, model_from, model_params, plausibility_from,
                          plausibility_params, tuning_from, tuning_params)


def air_params(controller_set: str) -> list[Param]:
    a = cascade_params(controller_set).air
    return (tuning_params('', a.tuning, 'C_T') + model_params('model.', a.model, 'G_T face -> air')
            + [Param('dt_s', a.dt_s, 'sample time, s', 1e-3, 3600.0, read_only=True),
               Param('face_min_c', a.face_min_c, 'lowest face reference, °C', -100.0, 300.0,
                     read_only=True),
               Param('face_max_c', a.face_max_c, 'highest face reference, °C', -100.0, 300.0,
                     read_only=True),
               Param('max_age_s', a.max_age_s, 'older inputs are stale: fault, zero duty',
                     1e-3, 3600.0, read_only=True),
               Param('measurement_filter_s', a.measurement_filter_s,
                     'first-order filter on the air measurement before C_T, s (0: none)',
                     0.0, 3600.0, read_only=True),
               Param('preview', DEFAULT.preview, 'feedforward from the reference ahead (the '
                     'player\'s reference_preview); false: the paper\'s pure cascade',
                     read_only=True),
               Param('neutral_face_c', 20.0, 'face temperature at zero duty (the ambient), °C: '
                     'the preview\'s model inverse is referred to it', -50.0, 100.0)]
            + plausibility_params(a.plausibility, 'air temperature') + GATE_PARAMS)


class AirLoopNode(LoopNode):
    def __init__(self, **kwargs) -> None:
        super().__init__('air_loop', **kwargs)
        cset = self.declare_parameter('controller_set', 'optimized').value
        specs = air_params(cset)
        v = declare(self, specs)
        self._params = AirLoopParams(tuning_from(v, ''), model_from(v, 'model.'), v['dt_s'],
                                     v['face_min_c'], v['face_max_c'], v['max_age_s'],
                                     v['measurement_filter_s'],
                                     plausibility=plausibility_from(v))
        self.loop = AirLoop(self._params)
        self.outer = None
        if v['preview']:
            cascade = cascade_params(cset)
            # the preview's parameters with both feedforwards (the face loop's preview): the
            # same PreviewParams the offline engine runs for preview=True
            self._preview = PreviewParams.default_trial(replace(cascade, air=self._params))
            self.outer = PreviewAirLoop(self.loop, PreviewFeedforward(self._preview,
                                                                      v['neutral_face_c']))
            self._n_ahead = self._preview.horizon_samples + 1
        self.setup_gate(v)
        self.add_input(Temperature, 'air_temperature', 'air', trigger=True,
                       value=lambda m: m.temperature)
        self.add_input(Temperature, 'reference', 'reference', value=lambda m: m.temperature)
        self.add_input(Temperature, 'cell_temperature', 'cell', value=lambda m: m.temperature)
        self.add_input(LoopState, 'face_loop/state', 'inner', lag_s=self._params.dt_s,
                       required=False, value=lambda m: m.saturated and not m.fault)
        if self.outer is not None:
            self.add_preview_input(self._n_ahead, self._params.dt_s)
        # a face reading dropped: the face loop does not compute that sample, so its state
        # of it (read at the next sample) never comes; this loop does not compute the sample
        # either (plant_sim applies 0 and goes on), in whatever order the messages come
        self.excuse_dropouts({'cell_temperature': ('inner',)}, skip=('cell_temperature',))
        self._pub = self.create_publisher(Temperature, 'cell_reference', DATA_QOS)
        ReadyAnnouncer(self, [(self._pub, 1), (self.state_pub, 0)], self.cycle_inputs)
        self._inner_seen = False
        names = [p.name for p in specs if not p.read_only]
        Retuner(self, names, self._retune)
        self.diag.set('OK', 'waiting for the first air sample', controller_set=cset)

    def _retune(self, values: dict, _changes: dict) -> None:
        nf = values['neutral_face_c']
        if not math.isfinite(nf):
            raise ValueError(f'neutral_face_c = {nf!r}: must be finite')
        self.loop.retune(tuning_from(values, ''))
        if self.outer is not None:
            self.outer.set_ambient(nf)

    def compute(self, t_s: float) -> None:
        age = self._params.max_age_s
        ref = self.fresh('reference', t_s, age)
        face = self.fresh('cell', t_s, age)
        inner = self.gate.value('inner')
        saturated = bool(inner) if inner is not None else False
        if self.outer is None:
            out = self.loop.step(t_s, ref, self.gate.value('air'), face_c=face,
                                 inner_saturated=saturated)
        else:
            out = self.outer.step(t_s, self.ahead(t_s, age), self.gate.value('air'),
                                  face_c=face, inner_saturated=saturated, reference_c=ref)
        self._pub.publish(temperature_msg('cell_reference', out, t_s))
        snap = self.loop.state
        self.publish_state(t_s, snap)
        extra = {}
        if self.outer is not None and self.outer.delay is not None:
            d = self.outer.measured_delay_s     # the face loop's, for the look-ahead
            extra['face_loop_delay_s'] = 'model' if d is None else round(d, 1)
            if self.outer.preview.params.amplitude_compensation:
                # the fitted loop's time constant, whose attenuation the feedforward inverts
                tau = self.outer.delay.tau_s
                extra['face_loop_tau_s'] = 'none' if tau is None else round(tau, 1)
        if self.outer is not None and self.outer.preview.params.recoverable:
            # how far the recoverable reference lowered this sample's (0: not lowered;
            # negative: raised, where the balanced form lags a fall)
            extra['reference_lowered_c'] = round(self.outer.lowered_c, 3)
        self.report(t_s, snap, face_reference_c=out, **extra)
        # from the next sample on, await the inner loop's state of this one if it is on the graph
        if not self._inner_seen:
            self._inner_seen = (self.gate.stamp('inner') > float('-inf')
                                or self.count_publishers('face_loop/state') > 0)
            self.gate.set_required('inner', self._inner_seen)


def main(args=None) -> int:
    return spin_node(AirLoopNode, args)
