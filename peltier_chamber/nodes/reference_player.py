"""``reference_player``: plays a cold-chain profile against ROS time and publishes ``reference``.

* The profile (the CSV format of ``docs/profiles.md``) is validated when the node starts; a bad file stops the node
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
from std_msgs.msg import Bool, Float64
from std_srvs.srv import Trigger

from peltier_chamber_msgs.srv import LoadProfile

from ..core.errors import PeltierChamberError
from ..core.playback import Playback
from ..core.profiles import ProfileLimits, load_profile
from .common import CLOCK_QOS, DATA_QOS, LATCHED_QOS, Diagnostics, Param, declare, spin_node
from .topics import TOPICS, from_stamp, temperature_msg


def default_profile_path() -> str:
    from ..core.config import config_dir
    return str(config_dir() / 'profiles' / 'cold_chain_24h.csv')


PARAMS = [
    Param('profile', '', 'profile CSV (empty: the bundled 24-h cold-chain trace)'),
    Param('interpolation', 'linear', 'between logger samples: linear or hold'),
    Param('dt_s', 1.0, 'publication period on wall time (hardware); in simulation one '
          'reference per /clock message', 0.01, 3600.0, read_only=True),
    Param('min_c', -10.0, 'lowest reference the chamber accepts, °C', -50.0, 100.0,
          read_only=True),
    Param('max_c', 60.0, 'highest reference the chamber accepts, °C', -50.0, 100.0,
          read_only=True),
    Param('max_gap_s', 6 * 3600.0, 'longest gap between profile samples, s', 1.0, 1e7,
          read_only=True),
]


class ReferencePlayer(Node):
    """Wiring only: the playback is :class:`~peltier_chamber.core.playback.Playback`."""

    def __init__(self, **kwargs) -> None:
        super().__init__('reference_player', **kwargs)
        p = declare(self, PARAMS)
        self._limits = ProfileLimits(p['min_c'], p['max_c'], p['max_gap_s'])
        profile = load_profile(p['profile'] or default_profile_path(), self._limits)
        self.playback = Playback(profile, p['interpolation'])
        self._published = 0
        self._pub = self.create_publisher(TOPICS['reference'].msg_class, 'reference', DATA_QOS)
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
        self.get_logger().info(f'playing {profile.source}: {profile.t_s.size} samples, '
                               f'{profile.duration_s / 3600:.2f} h ({p["interpolation"]})')

    # --- time -------------------------------------------------------------------------------
    def _on_clock(self, msg: ClockMsg) -> None:
        self._publish_at(from_stamp(msg.clock))

    def _on_timer(self) -> None:
        self._publish_at(self.get_clock().now().nanoseconds / 1e9)

    def _publish_at(self, t_s: float) -> None:
        pb = self.playback
        value = pb.advance(t_s)
        if value is None:
            return                  # the same sample twice (or time going back): publish once
        if pb.completed_now:
            self._done_pub.publish(Bool(data=True))
            self.get_logger().info(f'profile complete at t = {t_s:.0f} s')
        self._pub.publish(temperature_msg('reference', value, t_s))
        self._published += 1
        if self._published % 64 == 1:
            self._update_diag()

    # --- commands ---------------------------------------------------------------------------
    def _on_setpoint(self, msg: Float64) -> None:
        v = msg.data
        lim = self._limits
        if not (math.isfinite(v) and lim.min_c <= v <= lim.max_c):
            self.get_logger().warning(f'setpoint {v!r} °C refused: outside the chamber range '
                                      f'[{lim.min_c}, {lim.max_c}] °C or not finite')
            self._diag.set('WARN', f'setpoint {v!r} refused (range [{lim.min_c}, {lim.max_c}])')
            return
        self.playback.set_manual(v)
        self.get_logger().info(f'manual hold at {v} °C')
        self._update_diag()

    def _on_pause(self, request, response):
        self.playback.pause()
        response.success = True
        response.message = f'{self.playback.mode.value}: holding {self.playback.hold_c:.3f} °C'
        self._update_diag()
        return response

    def _on_resume(self, request, response):
        self.playback.resume()
        response.success = True
        response.message = (f'{self.playback.mode.value} at {self.playback.profile_time_s:.0f} s '
                            'of the profile')
        self._update_diag()
        return response

    def _on_load(self, request, response):
        try:
            profile = load_profile(request.path, self._limits)
            self.playback.load(profile, request.interpolation or None, request.start_now)
        except (PeltierChamberError, OSError) as exc:
            response.success = False
            response.message = str(exc)
            self.get_logger().warning(f'load_profile refused: {exc}')
            return response
        self._done_pub.publish(Bool(data=False))
        response.success = True
        response.message = (f'loaded {profile.source}: {profile.t_s.size} samples, '
                            f'{profile.duration_s / 3600:.2f} h; '
                            + ('playing' if request.start_now else 'waiting for resume'))
        self._update_diag()
        return response

    def _update_diag(self) -> None:
        pb = self.playback
        text, mode = pb.status()
        self._diag.set('OK', text, mode=mode, profile=pb.profile.source,
                       profile_time_s=pb.profile_time_s, profile_duration_s=pb.profile.duration_s,
                       reference_c=pb.value)


def main(args=None) -> int:
    return spin_node(ReferencePlayer, args)
