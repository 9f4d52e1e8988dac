"""``face_loop``: the inner loops C_Dh / C_Dc with the branch switch
(:class:`~peltier_chamber.core.control.FaceLoop`).

Subscribes ``cell_temperature`` (the trigger) and ``cell_reference``; publishes ``~/state`` and
then ``duty`` (std_msgs/Float64 in [-duty_max, duty_max], + heats; never NaN: a fault gives 0).

With ``preview`` (``docs/tracking.md``) it also awaits the player's ``reference_preview`` of
each sample, resamples it as the air_loop node does and runs the
:class:`~peltier_chamber.core.control.preview.PreviewFaceLoop`: the same FaceLoop around the
inverse of the face model along the feedforward face trajectory (the duty feedforward), as the
offline engine does with ``PreviewParams.default_trial``. A missing, stale or
non-finite preview gives zero duty and a fault flag.
"""
from __future__ import annotations

import math
from dataclasses import replace

from sensor_msgs.msg import Temperature
from std_msgs.msg import Float64

from ..core.config import cascade_params
from ..core.control import FaceLoop, FaceLoopParams
from ..core.control.duty import safe_duty
from ..core.control.preview import PreviewFaceLoop, PreviewFeedforward, PreviewParams
from ..core.trial_spec import DEFAULT
from .common import DATA_QOS, Param, declare, spin_node
from .loop_node import GATE_PARAMS, LoopNode
from .ready import ReadyAnnouncer
from .loop_params import (Retuner, model_from, model_params, plausibility_from,
                          plausibility_params, tuning_from, tuning_params)


def face_params(controller_set: str) -> list[Param]:
    f = cascade_params(controller_set).face
    ro = dict(read_only=True)
    return (tuning_params('heating.', f.heating, 'C_Dh')
            + tuning_params('cooling.', f.cooling, 'C_Dc')
            + model_params('heating_model.', f.heating_model, 'G_Dh duty -> face')
            + model_params('cooling_model.', f.cooling_model, 'G_Dc duty -> face')
            + [Param('dt_s', f.dt_s, 'sample time, s', 1e-3, 3600.0, **ro),
               Param('duty_max', f.duty_max, 'largest |duty|', 0.01, 1.0, **ro),
               Param('hysteresis_c', f.hysteresis_c, 'heating/cooling band, degC', 0.0, 20.0,
                     **ro),
               Param('min_dwell_s', f.min_dwell_s, 'shortest time between polarity changes, s',
                     0.0, 86400.0, **ro),
               Param('switch_filter_s', f.switch_filter_s, 'low-pass of the switch signal, s',
                     0.0, 3600.0, **ro),
               Param('neutral_face_c', f.neutral_face_c,
                     'face temperature at zero duty (the ambient), degC', -50.0, 100.0),
               Param('max_age_s', f.max_age_s, 'older inputs are stale: fault, zero duty',
                     1e-3, 3600.0, **ro),
               Param('preview', DEFAULT.preview, 'duty feedforward from the reference ahead '
                     '(the player\'s reference_preview); false: the paper\'s face loop', **ro)]
            + plausibility_params(f.plausibility, 'face temperature') + GATE_PARAMS)


class FaceLoopNode(LoopNode):
    def __init__(self, **kwargs) -> None:
        super().__init__('face_loop', **kwargs)
        cset = self.declare_parameter('controller_set', 'optimized').value
        specs = face_params(cset)
        v = declare(self, specs)
        self._params = FaceLoopParams(
            tuning_from(v, 'heating.'), tuning_from(v, 'cooling.'),
            model_from(v, 'heating_model.'), model_from(v, 'cooling_model.'), v['dt_s'],
            v['duty_max'], v['hysteresis_c'], v['min_dwell_s'], v['switch_filter_s'],
            v['neutral_face_c'], v['max_age_s'], plausibility=plausibility_from(v))
        self.loop = FaceLoop(self._params)
        self.inner = None
        if v['preview']:
            cascade = cascade_params(cset)
            pp = PreviewParams.default_trial(replace(cascade, face=self._params))
            self.inner = PreviewFaceLoop(self.loop, PreviewFeedforward(pp, v['neutral_face_c']))
            self._n_ahead = pp.horizon_samples + 1
        self.setup_gate(v)
        self.add_input(Temperature, 'cell_temperature', 'cell', trigger=True,
                       value=lambda m: m.temperature)
        self.add_input(Temperature, 'cell_reference', 'reference', value=lambda m: m.temperature)
        if self.inner is not None:
            self.add_preview_input(self._n_ahead, self._params.dt_s)
        # an air reading dropped: the air loop does not compute that sample, so its face
        # reference never comes; the sample is computed with the last one (until max_age_s)
        self.excuse_dropouts({'air_temperature': ('reference',)})
        self._pub = self.create_publisher(Float64, 'duty', DATA_QOS)
        ReadyAnnouncer(self, [(self._pub, 1), (self.state_pub, 0)], self.cycle_inputs)
        names = [p.name for p in specs if not p.read_only]
        Retuner(self, names, self._retune)
        self.diag.set('OK', 'waiting for the first face sample', controller_set=cset)

    def _retune(self, values: dict, changes: dict) -> None:
        heating = tuning_from(values, 'heating.')
        cooling = tuning_from(values, 'cooling.')
        nf = values['neutral_face_c']
        if not math.isfinite(nf):
            raise ValueError(f'neutral_face_c = {nf!r}: must be finite')
        self.loop.retune(heating, cooling)
        if self.inner is not None:
            self.inner.set_ambient(nf)
        else:
            self.loop.set_neutral(nf)

    def compute(self, t_s: float) -> None:
        age = self._params.max_age_s
        ref = self.fresh('reference', t_s, age)
        if self.inner is None:
            duty = self.loop.step(t_s, ref, self.gate.value('cell'))
        else:
            duty = self.inner.step(t_s, self.ahead(t_s, age), ref, self.gate.value('cell'))
        duty = safe_duty(duty)        # the one duty policy: an actuator never gets NaN
        snap = self.loop.state
        self.publish_state(t_s, snap)
        self._pub.publish(Float64(data=duty))
        self.report(t_s, snap, duty=duty, branch=snap.branch,
                    switches=self.loop.switch_count)


def main(args=None) -> int:
    return spin_node(FaceLoopNode, args)
