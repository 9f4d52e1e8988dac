"""``reference_player``: plays a cold-chain profile against ROS time and publishes ``reference``.

* The profile (DESIGN.md "Profiles") is validated when the node starts; a bad file stops the node
  with the file, line and reason before anything is published.
* Simulation (``use_sim_time``): one reference per ``/clock`` message, stamped with that time, so
  the lockstep loops get exactly the sample of the offline engine. Hardware (wall time): a timer
  at ``dt_s``.
* ``setpoint`` (std_msgs/Float64, any ROS tool) switches to a manual hold at that value from the
  next sample; values outside ``[min_c, max_c]`` or not finite are refused with a warning.
* ``~/pause`` holds the current value, ``~/resume`` returns to the profile where it was left
  (the profile clock stops during a pause or a manual hold, so the whole trace is still played),
  ``~/load_profile`` validates and loads another file.
* ``profile_complete`` (std_msgs/Bool, latched) turns true when the profile's end is reached; the
  last value is then held.
"""
from __future__ import annotations

import math

from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Temperature
from std_msgs.msg import Bool, Float64
from std_srvs.srv import Trigger

from peltier_chamber_msgs.srv import LoadProfile

from ..core.errors import PeltierChamberError
from ..core.profiles import INTERPOLATIONS, ProfileLimits, load_profile
from .common import (CLOCK_QOS, DATA_QOS, LATCHED_QOS, Diagnostics, Param, declare, from_stamp,
                     spin_node, to_stamp)


def default_profile_path() -> str:
    from ..core.config import config_dir
    return str(config_dir() / 'profiles' / 'cold_chain_24h.csv')


PARAMS = [
    Param('profile', '', 'profile CSV (empty: the bundled 24-h cold-chain trace)'),
    Param('interpolation', 'linear', 'between logger samples: linear or hold'),
    Param('dt_s', 1.0, 'publication period on wall time (hardware); in simulation one '
          'reference per /clock message', 0.01, 3600.0, read_only=True),
    Param('min_c', -10.0, 'lowest reference the chamber accepts, degC', -50.0, 100.0,
          read_only=True),
    Param('max_c', 60.0, 'highest reference the chamber accepts, degC', -50.0, 100.0,
          read_only=True),
    Param('max_gap_s', 6 * 3600.0, 'longest gap between profile samples, s', 1.0, 1e7,
          read_only=True),
]


class ReferencePlayer(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__('reference_player', **kwargs)
        p = declare(self, PARAMS)
        self._limits = ProfileLimits(p['min_c'], p['max_c'], p['max_gap_s'])
        if p['interpolation'] not in INTERPOLATIONS:
            raise PeltierChamberError(f'parameter interpolation = {p["interpolation"]!r}: must be '
                                      f'one of {INTERPOLATIONS}')
        self._interp = p['interpolation']
        self._profile = load_profile(p['profile'] or default_profile_path(), self._limits)
        self._mode = 'profile'        # profile | manual | paused | complete
        self._hold_c = math.nan
        self._profile_t = 0.0         # position in the profile, s
        self._offset_s = None         # ROS time of profile time 0 (moves on during holds)
        self._last_t = None           # ROS time of the last published sample, s
        self._value = math.nan
        self._published = 0
        self._pub = self.create_publisher(Temperature, 'reference', DATA_QOS)
        self._done_pub = self.create_publisher(Bool, 'profile_complete', LATCHED_QOS)
        self._done_pub.publish(Bool(data=False))
        self.create_subscription(Float64, 'setpoint', self._on_setpoint, DATA_QOS)
        self.create_service(Trigger, '~/pause', self._on_pause)
        self.create_service(Trigger, '~/resume', self._on_resume)
        self.create_service(LoadProfile, '~/load_profile', self._on_load)
        self._diag = Diagnostics(self)
        self._sim = self.get_parameter('use_sim_time').value
        if self._sim:
            self.create_subscription(ClockMsg, '/clock', self._on_clock, CLOCK_QOS)
        else:
            self.create_timer(p['dt_s'], self._on_timer)
        self._update_diag()
        self.get_logger().info(f'playing {self._profile.source}: {self._profile.t_s.size} samples, '
                               f'{self._profile.duration_s / 3600:.2f} h ({self._interp})')

    # --- time -------------------------------------------------------------------------------
    def _on_clock(self, msg: ClockMsg) -> None:
        self._publish_at(from_stamp(msg.clock))

    def _on_timer(self) -> None:
        self._publish_at(self.get_clock().now().nanoseconds / 1e9)

    def _publish_at(self, t_s: float) -> None:
        if self._last_t is not None and t_s <= self._last_t:
            return                  # the same sample twice (or time going back): publish once
        if self._offset_s is None:
            self._offset_s = t_s - self._profile_t
        elif self._mode != 'profile':
            self._offset_s += t_s - self._last_t    # the profile clock stands still
        self._last_t = t_s
        if self._mode in ('profile', 'complete'):
            self._profile_t = t_s - self._offset_s
        if self._mode == 'profile' and self._profile_t >= self._profile.duration_s:
            self._mode = 'complete'
            self._done_pub.publish(Bool(data=True))
            self.get_logger().info(f'profile complete at t = {t_s:.0f} s')
        if self._mode in ('manual', 'paused'):
            value = self._hold_c
        else:
            value = float(self._profile.at(min(self._profile_t, self._profile.duration_s),
                                           self._interp))
        self._value = value
        msg = Temperature(temperature=value, variance=0.0)
        msg.header.stamp = to_stamp(t_s)
        msg.header.frame_id = 'reference'
        self._pub.publish(msg)
        self._published += 1
        if self._published % 64 == 1:
            self._update_diag()

    # --- commands ---------------------------------------------------------------------------
    def _on_setpoint(self, msg: Float64) -> None:
        v = msg.data
        lim = self._limits
        if not (math.isfinite(v) and lim.min_c <= v <= lim.max_c):
            self.get_logger().warning(f'setpoint {v!r} degC refused: outside the chamber range '
                                      f'[{lim.min_c}, {lim.max_c}] degC or not finite')
            self._diag.set('WARN', f'setpoint {v!r} refused (range [{lim.min_c}, {lim.max_c}])')
            return
        self._mode = 'manual'
        self._hold_c = float(v)
        self.get_logger().info(f'manual hold at {v} degC')
        self._update_diag()

    def _on_pause(self, request, response):
        if self._mode == 'profile':
            self._mode = 'paused'
            self._hold_c = self._value if math.isfinite(self._value) else float(
                self._profile.at(self._profile_t, self._interp))
        response.success = True
        response.message = f'{self._mode}: holding {self._hold_c:.3f} degC'
        self._update_diag()
        return response

    def _on_resume(self, request, response):
        if self._mode in ('manual', 'paused'):
            self._mode = 'profile'
        response.success = True
        response.message = f'{self._mode} at {self._profile_t:.0f} s of the profile'
        self._update_diag()
        return response

    def _on_load(self, request, response):
        interp = request.interpolation or self._interp
        try:
            if interp not in INTERPOLATIONS:
                raise PeltierChamberError(f'interpolation {interp!r}: must be one of '
                                          f'{INTERPOLATIONS}')
            profile = load_profile(request.path, self._limits)
        except (PeltierChamberError, OSError) as exc:
            response.success = False
            response.message = str(exc)
            self.get_logger().warning(f'load_profile refused: {exc}')
            return response
        self._profile = profile
        self._interp = interp
        self._profile_t = 0.0
        self._offset_s = None
        self._done_pub.publish(Bool(data=False))
        if request.start_now:
            self._mode = 'profile'
        else:
            self._mode = 'paused'
            self._hold_c = self._value if math.isfinite(self._value) else float(
                profile.at(0.0, interp))
        response.success = True
        response.message = (f'loaded {profile.source}: {profile.t_s.size} samples, '
                            f'{profile.duration_s / 3600:.2f} h; '
                            + ('playing' if request.start_now else 'waiting for resume'))
        self._update_diag()
        return response

    def _update_diag(self) -> None:
        d = self._profile.duration_s
        values = dict(mode=self._mode, profile=self._profile.source, profile_time_s=self._profile_t,
                      profile_duration_s=d, reference_c=self._value)
        if self._mode == 'manual':
            self._diag.set('OK', f'manual hold at {self._hold_c:.2f} degC', **values)
        elif self._mode == 'paused':
            self._diag.set('OK', f'paused at {self._profile_t / 3600:.2f} h', **values)
        elif self._mode == 'complete':
            self._diag.set('OK', 'profile complete, holding the last value', **values)
        else:
            self._diag.set('OK', f'playing, {self._profile_t / 3600:.2f} of {d / 3600:.2f} h',
                           **values)


def main(args=None) -> int:
    return spin_node(ReferencePlayer, args)
