"""``plant_sim``: the simulated chamber (:class:`~peltier_chamber.core.chamber_sim.ChamberSim`),
owner of simulated time.

Lockstep: publish ``/clock`` and the sensor samples of sample k (``air_temperature``,
``cell_temperature``, ``humidity``; stamps k * dt_s), wait for the ``duty`` of that sample, hold it for one
sample, advance (publishing the modules' ``electrical_power`` over that sample), repeat. With ``real_time_factor`` 0 (default) the graph runs as fast as it can;
with F > 0 sample k is not published before k * dt_s / F of wall time from the start. A duty that
does not arrive is replaced by 0 (WARN): at once when the sample's face reading dropped out
(the face loop has nothing to compute), after ``duty_timeout_s`` of wall time when no node
publishes ``duty``, after ``stall_timeout_s`` while the face loop is there. So a missing controller never stalls the trial, the modules never keep a
stale command, and a slow controller or a loaded machine only slows the trial, never changes it.

The trial starts once the graph can carry every sample (the start handshake of
:mod:`~peltier_chamber.nodes.ready`): ``/clock`` and the sensor topics have matched every
subscription the graph knows (and ``cell_temperature`` at least ``wait_cell_subscribers``), a
``duty`` publisher is there, and the nodes of ``wait_ready_nodes`` said on ``lockstep_ready``
that their outputs reach their subscribers. It ends after
``duration_s`` (0: never): ``trial_complete`` (std_msgs/Bool, latched) turns true.

Start state and restart (``docs/resume.md``): with ``state_file`` set, the node keeps its
running state there (a JSON snapshot of the plant every ``state_every`` samples and each applied
duty appended to ``<state_file>.duties``). When that file exists at start, the node continues
from it instead of sample 0: a file written by a resume (``kind: start``) at its sample with its
plant state, no gap; one written by a ``plant_sim`` that was killed (``kind: running``) at the
plant exactly as it was after its last applied duty, then a few samples later at zero duty
(:func:`~peltier_chamber.core.lockstep.restart_gap_samples`), so the clock of the whole graph
goes on forward and the loops, seeing the gap, re-initialise bumplessly (WARN on
``/diagnostics`` with ``restarted_at_sample``, ``restart_gap_samples``).

Injected faults (parameters, settable at run time): ``fault_air`` / ``fault_face`` = ``none``,
``nan`` (the sensor reads NaN), ``stuck`` (repeats its last reading), ``dropout`` (publishes
no reading; says so on ``sensor_dropout``, std_msgs/Header with the sample's stamp and the
topic in ``frame_id``, so the loops do not wait for what the missing reading stops; a dropped
face reading is applied 0 at once: no duty can come for it), ``spike`` (one reading 10 °C high); ``ambient_c`` changes the ambient temperature of the plant from the next sample.
"""
from __future__ import annotations

import math
import os
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rcl_interfaces.msg import SetParametersResult
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import RelativeHumidity, Temperature
from std_msgs.msg import Bool, Float64
from std_srvs.srv import Trigger

from ..core.chamber_sim import PLANTS, ChamberSim
from ..core.lockstep import (FAULTS, LockstepPlant, Outcome, Phase, Readings, StateJournal,
                             read_state_file, resume_sim)
from .common import CLOCK_QOS, DATA_QOS, LATCHED_QOS, Diagnostics, Param, declare, spin_node, wall_s
from .ready import GIVE_UP_S, ReadyWaiter, unmatched_links
from .topics import humidity_msg, temperature_msg, to_stamp

PARAMS = [
    Param('plant', 'physical', f'plant model: one of {PLANTS}', read_only=True),
    Param('dt_s', 1.0, 'sample time, s', 1e-3, 3600.0, read_only=True),
    Param('ambient_c', 20.0, 'ambient temperature, °C', -40.0, 60.0),
    Param('initial_air_c', math.nan, 'chamber air at t = 0, °C (NaN: the ambient)',
          read_only=True),
    Param('seed', 0, 'seed of every random source of the sensors', 0, 2**31 - 1, read_only=True),
    Param('real_time_factor', 0.0, '0: as fast as the graph can go; F > 0: F times real time',
          0.0, 1e6),
    Param('duration_s', 0.0, 'trial length, s (0: run until stopped); counted from the '
          'profile start when duration_from_profile_start is set', 0.0, 1e9, read_only=True),
    Param('duration_from_profile_start', False, 'with a pre-conditioning player: the trial '
          'ends duration_s after the chamber time the player publishes on profile_start',
          read_only=True),
    Param('duty_timeout_s', 2.0, 'wall time to wait for the duty of a sample before applying 0 '
          'when no node publishes the duty (a dropped face reading: 0 at once)', 0.001, 600.0),
    Param('stall_timeout_s', 60.0, 'wall time to wait for the duty of a sample before applying 0 '
          'while its node is there (a slow node or machine only slows the trial)',
          0.001, 3600.0),
    Param('wait_cell_subscribers', 2, 'start once cell_temperature has this many subscribers',
          0, 100, read_only=True),
    Param('autostart', True, 'start as soon as the graph is ready; false: wait for ~/start',
          read_only=True),
    Param('wait_reference', True, 'also wait until reference has a publisher and a subscriber',
          read_only=True),
    Param('wait_ready_nodes', 'reference_player air_loop face_loop', 'start once these nodes '
          '(names in this namespace, space-separated; empty: none) said on lockstep_ready that '
          'their links are matched: their inputs found their publishers, their outputs reach '
          'their subscribers (nodes/ready.py)', read_only=True),
    Param('start_delay_s', 0.0, 'wall time between the graph being ready and sample 0 (lets '
          'peers in other processes finish matching)', 0.0, 60.0, read_only=True),
    Param('load_mass_kg', 0.0, 'product load in the chamber, kg (physical plant)', 0.0, 1000.0,
          read_only=True),
    Param('door_open', False, 'the chamber door is open (physical plant: air exchange with the '
          'room, a sensible and latent load)'),
    Param('fault_air', 'none', f'injected air sensor fault: one of {FAULTS}'),
    Param('fault_face', 'none', f'injected face sensor fault: one of {FAULTS}'),
    Param('state_file', '', 'keep the running state here and, when it exists at start, '
          'continue from it (a resume\'s start state or a restart; docs/resume.md); empty: '
          'start at sample 0, keep nothing', read_only=True),
    Param('state_every', 256, 'samples between snapshots of the state file (the duties in '
          'between are journaled)', 1, 1_000_000, read_only=True),
]


class PlantSim(Node):
    """Wiring only: the cycle is :class:`~peltier_chamber.core.lockstep.LockstepPlant`."""

    def __init__(self, **kwargs) -> None:
        super().__init__('plant_sim', **kwargs)
        v = declare(self, PARAMS)
        air0 = v['initial_air_c']
        sim = ChamberSim(v['plant'], dt_s=v['dt_s'], ambient_c=v['ambient_c'],
                         seed=v['seed'], initial_air_c=None if math.isnan(air0) else air0,
                         plant_overrides={'load_mass_kg': v['load_mass_kg']}
                         if v['load_mass_kg'] else None)
        dt = v['dt_s']
        self._duration_s = v['duration_s']
        from_start = v['duration_from_profile_start'] and self._duration_s > 0
        self.stepper = LockstepPlant(
            sim, samples=int(v['duration_s'] // dt) + 1 if v['duration_s'] > 0 and not from_start
            else None,
            real_time_factor=v['real_time_factor'], duty_timeout_s=v['duty_timeout_s'],
            stall_timeout_s=v['stall_timeout_s'])
        for key in ('fault_air', 'fault_face'):
            self.stepper.set_fault(key[6:], v[key])
        self.sim = sim
        self.start_sample, self.restart_gap, self._journal = 0, 0, None
        restart_note = ''
        path = v['state_file']
        if path:
            if os.path.exists(path):
                state = read_state_file(path)
                self.start_sample, self.restart_gap = resume_sim(
                    sim, state, real_time_factor=v['real_time_factor'], now_wall_s=time.time())
                if state.kind == 'running':
                    restart_note = (f'restarted from {path}: the plant as after sample '
                                    f'{state.sample + len(state.duties) - 1}, continuing at '
                                    f'sample {self.start_sample} after {self.restart_gap} '
                                    'samples at zero duty')
                    self.get_logger().warning(restart_note)
                else:
                    self.get_logger().info(f'resumed from {path} at sample {self.start_sample}')
            self._journal = StateJournal(path, v['state_every'])
        # simulation only: the modules' electrical power over the sample just held (W)
        self._power_pub = (self.create_publisher(Float64, 'electrical_power', DATA_QOS)
                           if hasattr(sim.plant, 'power_w') else None)
        self._humidity_pub = (self.create_publisher(RelativeHumidity, 'humidity', DATA_QOS)
                              if hasattr(sim.plant, 'relative_humidity') else None)
        self._wait_cells = v['wait_cell_subscribers']
        self._wait_ref = v['wait_reference']
        self._start_delay = v['start_delay_s']
        self._ready_since = None
        self._clock_note = False
        self._start_requested = v['autostart']
        self.create_service(Trigger, '~/start', self._on_start)
        self._clock_pub = self.create_publisher(ClockMsg, '/clock', CLOCK_QOS)
        self._air_pub = self.create_publisher(Temperature, 'air_temperature', DATA_QOS)
        self._cell_pub = self.create_publisher(Temperature, 'cell_temperature', DATA_QOS)
        from std_msgs.msg import Header
        self._dropout_pub = self.create_publisher(Header, 'sensor_dropout', DATA_QOS)
        self._header = Header
        self._done_pub = self.create_publisher(Bool, 'trial_complete', LATCHED_QOS)
        self._done_pub.publish(Bool(data=False))
        self._duty_sub = self.create_subscription(Float64, 'duty', self._on_duty, DATA_QOS)
        self._created_wall, self._wait_note, self._late_note = wall_s(), False, False
        self._ready_waiter = ReadyWaiter(self, v['wait_ready_nodes'].split())
        self._outputs = [(self._clock_pub, 1), (self._air_pub, 1),
                         (self._cell_pub, self._wait_cells), (self._dropout_pub, 0)] + [
            (p, 0) for p in (self._power_pub, self._humidity_pub) if p is not None]
        if from_start:
            self.create_subscription(Float64, 'profile_start', self._on_profile_start,
                                     LATCHED_QOS)
        self.add_on_set_parameters_callback(self._on_params)
        self.diag = Diagnostics(self)
        self.diag.set('OK', 'waiting for the controllers', plant=v['plant'])
        self._restart_note = restart_note
        self._note_until = 0.0
        if restart_note:      # with the true state it continues from (17 digits)
            self.diag.set('WARN', restart_note, restarted_at_sample=self.start_sample,
                          restart_gap_samples=self.restart_gap,
                          restart_air_true_c=f'{float(sim.plant.air_c):.17g}',
                          restart_face_true_c=f'{float(sim.plant.face_c):.17g}')
        self._timer = self.create_timer(0.005, self._on_tick,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))

    @property
    def state(self) -> str:
        return self.stepper.phase.value

    @property
    def duty_timeouts(self) -> int:
        return self.stepper.duty_timeouts

    @property
    def bad_duties(self) -> int:
        return self.stepper.bad_duties

    def _on_profile_start(self, msg: Float64) -> None:
        """The profile started at chamber time msg.data: the trial ends duration_s later."""
        if math.isfinite(msg.data) and self.stepper.samples is None:
            self.stepper.samples = int((msg.data + self._duration_s) // self.sim.dt_s) + 1
            self.get_logger().info(f'profile started at t = {msg.data:.0f} s: the trial ends '
                                   f'after sample {self.stepper.samples - 1}')

    def _on_start(self, request, response):
        self._start_requested = True
        response.success = True
        response.message = f'{self.state}: the trial starts once the controllers are matched'
        return response

    # --- parameters ---------------------------------------------------------------------------
    def _on_params(self, params) -> SetParametersResult:
        for p in params:
            if p.name in ('fault_air', 'fault_face') and p.value not in FAULTS:
                return SetParametersResult(successful=False,
                                           reason=f'{p.name} = {p.value!r}: one of {FAULTS}')
            if p.name == 'door_open' and not hasattr(self.sim.plant, 'door_open'):
                return SetParametersResult(successful=False, reason=(
                    f'plant {self.sim.plant_name!r} has no door model'))
        for p in params:
            if p.name == 'ambient_c':
                self.sim.plant.ambient_c = p.value
            elif p.name == 'real_time_factor':
                self.stepper.set_real_time_factor(p.value)
            elif p.name == 'duty_timeout_s':
                self.stepper.duty_timeout_s = p.value
            elif p.name == 'stall_timeout_s':
                self.stepper.stall_timeout_s = p.value
            elif p.name == 'door_open':
                self.sim.plant.door_open = bool(p.value)
            elif p.name in ('fault_air', 'fault_face'):
                self.stepper.set_fault(p.name[6:], p.value)
        return SetParametersResult(successful=True)

    # --- the lockstep cycle ---------------------------------------------------------------------
    def _ready(self) -> bool:
        # the start handshake (nodes/ready.py): what this node publishes reaches every
        # subscriber, and the lockstep nodes said the same of theirs
        unmatched = unmatched_links(self, self._outputs)
        late = unmatched
        if late and wall_s() - self._created_wall > GIVE_UP_S:    # as ReadyAnnouncer
            if not self._late_note:
                self._late_note = True
                self.get_logger().warning(f'outputs not matched after {GIVE_UP_S:g} s: '
                                          f'{"; ".join(late)} (a subscription with an '
                                          'incompatible QoS?); starting anyway')
            late = []
        duty_pub = self._duty_publisher()
        ok = duty_pub and not self._ready_waiter.missing() and not late
        if not ok and not self._wait_note and wall_s() - self._created_wall > 10.0:
            self._wait_note = True
            self.get_logger().warning(
                'still waiting to start after 10 s: '
                + '; '.join(([] if duty_pub else ['no duty publisher'])
                            + [f'{n} not ready' for n in self._ready_waiter.missing()]
                            + unmatched))
        if ok and self._wait_ref:
            ok = self.count_publishers('reference') >= 1 and self.count_subscribers('reference') >= 1
        if ok and self.count_publishers(self._clock_pub.topic_name) > 1:
            # another publisher on this clock: a second chamber, or (after a restart) the
            # killed plant_sim, until discovery drops it; the loops would fault on two clocks
            ok = False
            if not self._clock_note:
                self._clock_note = True
                self.get_logger().warning(f'{self._clock_pub.topic_name} has another publisher:'
                                          ' waiting until it is gone before the first sample')
        if not ok:
            self._ready_since = None
            return False
        if self._ready_since is None:
            self._ready_since = wall_s()
        return wall_s() - self._ready_since >= self._start_delay

    def _on_tick(self) -> None:
        st = self.stepper
        if st.phase is Phase.WAITING:
            if self._start_requested and self._ready():
                self.get_logger().info('controllers matched: trial starts'
                                       + (f' at sample {self.sim.k}' if self.sim.k else ''))
                if self._journal is not None:
                    self._journal.snapshot(self.sim, time.time())
                if self._restart_note:            # WARN at once, held for 10 s of wall time
                    self._note_until = time.monotonic() + 10.0
                    self.diag.publish()
                self._publish(st.begin(wall_s()))
            return
        self._handle(st.tick(wall_s(), self._duty_publisher))

    def _duty_publisher(self) -> bool:
        return self._duty_sub.get_publisher_count() >= 1

    def _on_duty(self, msg: Float64) -> None:
        self._handle(self.stepper.receive_duty(msg.data, wall_s()))

    def _handle(self, out: Outcome) -> None:
        st = self.stepper
        if out.timed_out:
            text = (f'no duty for sample {self.sim.k - 1}: its face reading dropped out, or none '
                    f'within {st.duty_timeout_s} s (no duty publisher) or '
                    f'{st.stall_timeout_s} s: applied 0 ({st.duty_timeouts} timeouts)')
            self.diag.set('WARN', text, duty_timeouts=st.duty_timeouts)
            if st.duty_timeouts == 1 or st.duty_timeouts % 1000 == 0:
                self.get_logger().warning(text)
        if out.duty_note:
            self.diag.set('WARN', out.duty_note, bad_duties=st.bad_duties)
        if out.applied_duty is not None:
            if self._journal is not None:
                self._journal.applied(self.sim, out.applied_duty, time.time())
            if self._power_pub is not None:
                self._power_pub.publish(Float64(data=float(self.sim.plant.power_w)))
        if out.completed:
            self._done_pub.publish(Bool(data=True))
            self.diag.set('OK', f'trial complete: {self.sim.k} samples', samples=self.sim.k)
            self.get_logger().info(f'trial complete: {self.sim.k} samples')
        if out.readings is not None:
            self._publish(out.readings)

    def _publish(self, r: Readings) -> None:
        s = r.sample
        stamp = to_stamp(s.t_s)
        self._clock_pub.publish(ClockMsg(clock=stamp))
        if r.air_c is not None:
            self._air_pub.publish(temperature_msg('air_temperature', r.air_c, stamp=stamp))
        else:                       # dropped on purpose: the loops stop waiting for it
            self._dropout_pub.publish(self._header(stamp=stamp, frame_id='air_temperature'))
        if r.face_c is not None:
            self._cell_pub.publish(temperature_msg('cell_temperature', r.face_c, stamp=stamp))
        else:
            self._dropout_pub.publish(self._header(stamp=stamp, frame_id='cell_temperature'))
        if self._humidity_pub is not None:
            self._humidity_pub.publish(humidity_msg(self.sim.relative_humidity, stamp=stamp))
        if s.k % 256 == 0:
            timeouts = self.stepper.duty_timeouts
            held = self._restart_note and time.monotonic() < self._note_until
            self.diag.set('OK' if not (timeouts or held) else 'WARN',
                          (f'{self._restart_note}; ' if held else '')
                          + f'sample {s.k}, t = {s.t_s / 3600:.2f} h', sample=s.k,
                          air_true_c=s.air_true_c, face_true_c=s.face_true_c,
                          duty_timeouts=timeouts)


    def destroy_node(self) -> None:
        if self._journal is not None:
            self._journal.close()
        super().destroy_node()


def main(args=None) -> int:
    return spin_node(PlantSim, args)
