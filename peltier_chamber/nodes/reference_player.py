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

from peltier_chamber_msgs.msg import ReferencePreview
from peltier_chamber_msgs.srv import LoadProfile

from ..core.errors import PeltierChamberError
from ..core.playback import PREVIEW_STEP_S, Mode, Playback, PreconditionParams
from ..core.profiles import ProfileLimits, load_profile
from .common import CLOCK_QOS, DATA_QOS, LATCHED_QOS, Diagnostics, Param, declare, spin_node
from .topics import TOPICS, from_stamp, temperature_msg, to_ns, to_stamp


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
    Param('publish_preview', True, 'publish reference_preview: the reference ahead at '
          'PREVIEW_STEP_S spacing, for the air loop\'s feedforward', read_only=True),
    Param('preview_horizon_s', 1200.0, 'how far ahead reference_preview reaches, s', 10.0,
          86400.0, read_only=True),
    Param('precondition', False, 'hold the first reference until the air has settled, then '
          'start the profile clock (docs/node_graph.md, "Pre-conditioning")', read_only=True),
    Param('precondition_tolerance_c', 0.2, 'settled: |air - first reference| within this, °C',
          0.01, 10.0, read_only=True),
    Param('precondition_hold_s', 600.0, 'settled: for this long, s', 1.0, 86400.0,
          read_only=True),
    Param('precondition_timeout_s', 12 * 3600.0, 'start the profile anyway after this, s',
          1.0, 1e6, read_only=True),
    Param('precondition_filter_s', 60.0, 'first-order filter of the air judged, s', 0.001,
          3600.0, read_only=True),
]


class ReferencePlayer(Node):
    """Wiring only: the playback is :class:`~peltier_chamber.core.playback.Playback`."""

    def __init__(self, **kwargs) -> None:
        super().__init__('reference_player', **kwargs)
        p = declare(self, PARAMS)
        self._limits = ProfileLimits(p['min_c'], p['max_c'], p['max_gap_s'])
        profile = load_profile(p['profile'] or default_profile_path(), self._limits)
        pc = PreconditionParams(p['precondition'], p['precondition_tolerance_c'],
                                p['precondition_hold_s'], p['precondition_timeout_s'],
                                p['precondition_filter_s'])
        self.playback = Playback(profile, p['interpolation'], pc)
        self._published = 0
        # pre-conditioning judges the air of the previous sample (as the offline engine does):
        # a clock that comes before that sample's air waits for it (at most one newer clock)
        self._air: dict[int, float] = {}
        self._prev_ns: int | None = None
        self._pending: float | None = None
        self._start_pub = self.create_publisher(Float64, 'profile_start', LATCHED_QOS)
        self._preview_pub = None
        if p['publish_preview']:
            self._preview_pub = self.create_publisher(ReferencePreview, 'reference_preview',
                                                      DATA_QOS)
            self._preview_n = int(math.ceil(p['preview_horizon_s'] / PREVIEW_STEP_S)) + 1
        self._pub = self.create_publisher(TOPICS['reference'].msg_class, 'reference', DATA_QOS)
        self._done_pub = self.create_publisher(Bool, 'profile_complete', LATCHED_QOS)
        self._done_pub.publish(Bool(data=False))
        self.create_subscription(Float64, 'setpoint', self._on_setpoint, DATA_QOS)
        self.create_service(Trigger, '~/pause', self._on_pause)
        self.create_service(Trigger, '~/resume', self._on_resume)
        self.create_service(LoadProfile, '~/load_profile', self._on_load)
        self._diag = Diagnostics(self)
        if pc.enabled:
            self.create_subscription(TOPICS['air_temperature'].msg_class, 'air_temperature',
                                     self._on_air, DATA_QOS)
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

    def _on_air(self, msg) -> None:
        ns = to_ns(msg.header.stamp)
        self._air[ns] = msg.temperature
        if len(self._air) > 8:
            self._air.pop(min(self._air))
        if self._pending is not None and ns == self._prev_ns:
            t, self._pending = self._pending, None
            self._publish_at(t)

    def _publish_at(self, t_s: float) -> None:
        pb = self.playback
        air = math.nan
        if pb.mode is Mode.PRECONDITION:
            if self._pending is not None and t_s > self._pending:
                pending, self._pending = self._pending, None    # its air never came: judge
                self._advance(pending, math.nan)                # that sample without it
            if self._prev_ns is not None:
                air = self._air.get(self._prev_ns, None)
                if air is None:
                    self._pending = t_s
                    return
        self._advance(t_s, air)

    def _advance(self, t_s: float, air_c: float) -> None:
        pb = self.playback
        was_started = pb.profile_start_s is not None
        value = pb.advance(t_s, air_c)
        if value is None:
            return                  # the same sample twice (or time going back): publish once
        self._prev_ns = round(t_s * 1e9)
        if not was_started and pb.profile_start_s is not None:
            self._start_pub.publish(Float64(data=pb.profile_start_s))
            if pb.precondition.enabled:
                self.get_logger().info(
                    f'pre-conditioning done at t = {t_s:.0f} s'
                    + (' (timed out: the air never settled)' if pb.precondition_timed_out
                       else '') + ': the profile starts')
                self._update_diag()
        if pb.completed_now:
            self._done_pub.publish(Bool(data=True))
            self.get_logger().info(f'profile complete at t = {t_s:.0f} s')
        if self._preview_pub is not None:       # before the reference: the air loop's trigger
            m = ReferencePreview(step_s=PREVIEW_STEP_S, temperature_c=pb.preview(
                self._preview_n, PREVIEW_STEP_S).tolist())
            m.header.stamp = to_stamp(t_s)
            m.header.frame_id = 'reference'
            self._preview_pub.publish(m)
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
        level = 'WARN' if pb.precondition_timed_out else 'OK'
        self._diag.set(level, text, mode=mode, profile=pb.profile.source,
                       profile_start_s=pb.profile_start_s if pb.profile_start_s is not None
                       else math.nan,
                       profile_time_s=pb.profile_time_s, profile_duration_s=pb.profile.duration_s,
                       reference_c=pb.value)


def main(args=None) -> int:
    return spin_node(ReferencePlayer, args)
