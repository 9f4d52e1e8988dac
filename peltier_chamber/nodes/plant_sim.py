"""``plant_sim``: the simulated chamber (:class:`~peltier_chamber.core.chamber_sim.ChamberSim`),
owner of simulated time.

Lockstep: publish ``/clock`` and the sensor samples of sample k (``air_temperature``,
``cell_temperature``, ``humidity``; stamps k * dt_s), wait for the ``duty`` of that sample, hold it for one
sample, advance (publishing the modules' ``electrical_power`` over that sample), repeat. With ``real_time_factor`` 0 (default) the graph runs as fast as it can;
with F > 0 sample k is not published before k * dt_s / F of wall time from the start. A duty that
does not arrive within ``duty_timeout_s`` of wall time is replaced by 0 (WARN), so a missing
controller never stalls the trial and the modules never keep a stale command.

The trial starts once the controllers are matched (``wait_cell_subscribers`` subscribers on
``cell_temperature``, one on ``air_temperature``, a ``duty`` publisher) and ends after
``duration_s`` (0: never): ``trial_complete`` (std_msgs/Bool, latched) turns true.

Injected faults (parameters, settable at run time): ``fault_air`` / ``fault_face`` = ``none``,
``nan`` (the sensor reads NaN), ``stuck`` (repeats its last reading), ``dropout`` (publishes
nothing); ``ambient_c`` changes the ambient temperature of the plant from the next sample.
"""
from __future__ import annotations

import math

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rcl_interfaces.msg import SetParametersResult
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import RelativeHumidity, Temperature
from std_msgs.msg import Bool, Float64
from std_srvs.srv import Trigger

from ..core.chamber_sim import PLANTS, ChamberSim
from ..core.errors import PeltierChamberError
from .common import (CLOCK_QOS, DATA_QOS, LATCHED_QOS, Diagnostics, Param, declare, spin_node,
                     to_stamp, wall_s)

FAULTS = ('none', 'nan', 'stuck', 'dropout')

PARAMS = [
    Param('plant', 'physical', f'plant model: one of {PLANTS}', read_only=True),
    Param('dt_s', 1.0, 'sample time, s', 1e-3, 3600.0, read_only=True),
    Param('ambient_c', 20.0, 'ambient temperature, degC', -40.0, 60.0),
    Param('initial_air_c', math.nan, 'chamber air at t = 0, degC (NaN: the ambient)',
          read_only=True),
    Param('seed', 0, 'seed of every random source of the sensors', 0, 2**31 - 1, read_only=True),
    Param('real_time_factor', 0.0, '0: as fast as the graph can go; F > 0: F times real time',
          0.0, 1e6),
    Param('duration_s', 0.0, 'trial length, s (0: run until stopped)', 0.0, 1e9, read_only=True),
    Param('duty_timeout_s', 2.0, 'wall time to wait for the duty of a sample before applying 0',
          0.001, 600.0),
    Param('wait_cell_subscribers', 2, 'start once cell_temperature has this many subscribers',
          0, 100, read_only=True),
    Param('autostart', True, 'start as soon as the graph is ready; false: wait for ~/start',
          read_only=True),
    Param('wait_reference', True, 'also wait until reference has a publisher and a subscriber',
          read_only=True),
    Param('start_delay_s', 0.0, 'wall time between the graph being ready and sample 0 (lets '
          'peers in other processes finish matching)', 0.0, 60.0, read_only=True),
    Param('load_mass_kg', 0.0, 'product load in the chamber, kg (physical plant)', 0.0, 1000.0,
          read_only=True),
    Param('door_open', False, 'the chamber door is open (physical plant: air exchange with the '
          'room, a sensible and latent load)'),
    Param('fault_air', 'none', f'injected air sensor fault: one of {FAULTS}'),
    Param('fault_face', 'none', f'injected face sensor fault: one of {FAULTS}'),
]


class PlantSim(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__('plant_sim', **kwargs)
        v = declare(self, PARAMS)
        for key in ('fault_air', 'fault_face'):
            if v[key] not in FAULTS:
                raise PeltierChamberError(f'parameter {key} = {v[key]!r}: must be one of {FAULTS}')
        air0 = v['initial_air_c']
        self.sim = ChamberSim(v['plant'], dt_s=v['dt_s'], ambient_c=v['ambient_c'],
                              seed=v['seed'], initial_air_c=None if math.isnan(air0) else air0,
                              plant_overrides={'load_mass_kg': v['load_mass_kg']}
                              if v['load_mass_kg'] else None)
        # simulation only: the modules' electrical power over the sample just held (W)
        self._power_pub = (self.create_publisher(Float64, 'electrical_power', DATA_QOS)
                           if hasattr(self.sim.plant, 'power_w') else None)
        self._humidity_pub = (self.create_publisher(RelativeHumidity, 'humidity', DATA_QOS)
                              if hasattr(self.sim.plant, 'relative_humidity') else None)
        self._rtf = v['real_time_factor']
        self._timeout = v['duty_timeout_s']
        self._faults = {'air': v['fault_air'], 'face': v['fault_face']}
        self._last_reading = {'air': math.nan, 'face': math.nan}
        dt = v['dt_s']
        self._n = int(v['duration_s'] // dt) + 1 if v['duration_s'] > 0 else None
        self._wait_cells = v['wait_cell_subscribers']
        self._wait_ref = v['wait_reference']
        self._start_delay = v['start_delay_s']
        self._ready_since = None
        self._start_requested = v['autostart']
        self.create_service(Trigger, '~/start', self._on_start)
        self._clock_pub = self.create_publisher(ClockMsg, '/clock', CLOCK_QOS)
        self._air_pub = self.create_publisher(Temperature, 'air_temperature', DATA_QOS)
        self._cell_pub = self.create_publisher(Temperature, 'cell_temperature', DATA_QOS)
        self._done_pub = self.create_publisher(Bool, 'trial_complete', LATCHED_QOS)
        self._done_pub.publish(Bool(data=False))
        self._duty_sub = self.create_subscription(Float64, 'duty', self._on_duty, DATA_QOS)
        self.add_on_set_parameters_callback(self._on_params)
        self.diag = Diagnostics(self)
        self.diag.set('OK', 'waiting for the controllers', plant=v['plant'])
        self.state = 'waiting'        # waiting | running | complete
        self._awaiting = False
        self._sent_wall = 0.0
        self._due_wall = None
        self._start_wall = None
        self.duty_timeouts = 0
        self.bad_duties = 0
        self._timer = self.create_timer(0.005, self._on_tick,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))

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
        for p in params:
            if p.name == 'ambient_c':
                self.sim.plant.ambient_c = p.value
            elif p.name == 'real_time_factor':
                self._rtf = p.value
                self._start_wall = None   # pace from now on
            elif p.name == 'duty_timeout_s':
                self._timeout = p.value
            elif p.name == 'door_open':
                if not hasattr(self.sim.plant, 'door_open'):
                    return SetParametersResult(successful=False, reason=(
                        f'plant {self.sim.plant_name!r} has no door model'))
                self.sim.plant.door_open = bool(p.value)
            elif p.name in ('fault_air', 'fault_face'):
                self._faults[p.name[6:]] = p.value
        return SetParametersResult(successful=True)

    # --- the lockstep cycle ---------------------------------------------------------------------
    def _ready(self) -> bool:
        ok = (self._air_pub.get_subscription_count() >= 1
              and self._cell_pub.get_subscription_count() >= self._wait_cells
              and self._duty_sub.get_publisher_count() >= 1)
        if ok and self._wait_ref:
            ok = self.count_publishers('reference') >= 1 and self.count_subscribers('reference') >= 1
        if not ok:
            self._ready_since = None
            return False
        if self._ready_since is None:
            self._ready_since = wall_s()
        return wall_s() - self._ready_since >= self._start_delay

    def _on_tick(self) -> None:
        now = wall_s()
        if self.state == 'waiting':
            if self._start_requested and self._ready():
                self.state = 'running'
                self.get_logger().info('controllers matched: trial starts')
                self._publish_sample()
            return
        if self.state != 'running':
            return
        if self._awaiting and now - self._sent_wall > self._timeout:
            self.duty_timeouts += 1
            self.diag.set('WARN', f'no duty for sample {self.sim.k} within {self._timeout} s: '
                          'applied 0', duty_timeouts=self.duty_timeouts)
            self._advance(0.0)
        elif self._due_wall is not None and now >= self._due_wall:
            self._due_wall = None
            self._publish_sample()

    def _on_duty(self, msg: Float64) -> None:
        if self.state == 'running' and self._awaiting:
            self._advance(msg.data)

    def _advance(self, duty: float) -> None:
        self._awaiting = False
        if not (math.isfinite(duty) and -1.0 <= duty <= 1.0):
            self.bad_duties += 1
            self.diag.set('WARN', f'duty {duty!r} outside [-1, 1] or not finite: clipped / 0',
                          bad_duties=self.bad_duties)
            duty = min(max(duty, -1.0), 1.0) if math.isfinite(duty) else 0.0
        self.sim.apply(duty)
        if self._power_pub is not None:
            self._power_pub.publish(Float64(data=float(self.sim.plant.power_w)))
        if self._n is not None and self.sim.k >= self._n:
            self.state = 'complete'
            self._done_pub.publish(Bool(data=True))
            self.diag.set('OK', f'trial complete: {self.sim.k} samples', samples=self.sim.k)
            self.get_logger().info(f'trial complete: {self.sim.k} samples')
            return
        if self._rtf > 0:
            t = self.sim.t_s
            if self._start_wall is None:
                self._start_wall = wall_s() - t / self._rtf
            self._due_wall = self._start_wall + t / self._rtf
            if wall_s() < self._due_wall:
                return
            self._due_wall = None
        self._publish_sample()

    def _reading(self, which: str, value: float):
        fault = self._faults[which]
        if fault == 'nan':
            value = math.nan
        elif fault == 'stuck' and math.isfinite(self._last_reading[which]):
            value = self._last_reading[which]
        elif fault == 'dropout':
            return None
        self._last_reading[which] = value
        return value

    def _publish_sample(self) -> None:
        s = self.sim.sample()
        stamp = to_stamp(s.t_s)
        self._clock_pub.publish(ClockMsg(clock=stamp))
        air = self._reading('air', s.air_c)
        face = self._reading('face', s.face_c)
        if air is not None:
            m = Temperature(temperature=air, variance=0.0)
            m.header.stamp = stamp
            m.header.frame_id = 'chamber_air'
            self._air_pub.publish(m)
        if face is not None:
            m = Temperature(temperature=face, variance=0.0)
            m.header.stamp = stamp
            m.header.frame_id = 'module_face'
            self._cell_pub.publish(m)
        if self._humidity_pub is not None:
            m = RelativeHumidity(relative_humidity=self.sim.relative_humidity, variance=0.0)
            m.header.stamp = stamp
            m.header.frame_id = 'chamber_air'
            self._humidity_pub.publish(m)
        self._awaiting = True
        self._sent_wall = wall_s()
        if s.k % 256 == 0:
            self.diag.set('OK' if not self.duty_timeouts else 'WARN',
                          f'sample {s.k}, t = {s.t_s / 3600:.2f} h', sample=s.k,
                          air_true_c=s.air_true_c, face_true_c=s.face_true_c,
                          duty_timeouts=self.duty_timeouts)


def main(args=None) -> int:
    return spin_node(PlantSim, args)
