"""``hardware_interface``: the chamber's ESP32 over the serial link, as a lifecycle node.

configure opens the port, does the version handshake and sends the configuration (watchdog,
face / air limits, polarity dead time, telemetry period); activate starts publishing; deactivate
commands zero duty, disabled; cleanup closes the port. The reader thread feeds the decoder, so
the executor never blocks.

Time: the graph runs on the chamber's own clock. Telemetry carries the device's millisecond
counter; :class:`~peltier_chamber.link.device_clock.DeviceClock` turns it into chamber time and,
each time that reaches the next multiple of ``sample_period_s`` (the controllers' sample time),
the node publishes ``/clock`` and one sample of the same sensor topics as ``plant_sim``
(``air_temperature``, ``cell_temperature``, ``humidity``) stamped with it, so the other nodes
run with ``use_sim_time`` exactly as in simulation (also on a virtual device running faster than
real time). ``duty`` is forwarded to the device as soon as it arrives and repeated every
``command_period_s`` of wall time while it is fresh: received within two controller periods of
chamber time. A controller node that stops publishing therefore stops the PWM: after two
periods the node commands zero (disabled) once, says so with an ERROR, and the device's watchdog
(only COMMAND frames feed it) holds zero whatever happens to the host.

Configuration: the device accepts the watchdog (100-2,000 ms), dead time (>= 100 ms), telemetry
period and limits only inside its safe ranges and what its sensors can read (the face NTCs read
about -20...+70 degC, ``firmware/README.md``); a refusal fails configure with the device's
reason by name.

Link loss: ERROR on ``/diagnostics`` at once; nothing is published (no stale value as fresh, and
no ``/clock``: the graph waits); the duty to send is reset to 0, which the device's watchdog has
applied meanwhile; the node reconnects with exponential backoff. When samples return, chamber
time shows the gap and the loops re-initialise from the zero duty (core ``cascade``, "Gaps"), so
control resumes without a duty step.
"""
from __future__ import annotations

import queue
import time

from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import Node as LifecycleNode
from rclpy.lifecycle import TransitionCallbackReturn
from sensor_msgs.msg import RelativeHumidity, Temperature
from std_msgs.msg import Float64

from rosgraph_msgs.msg import Clock as ClockMsg

from ..core.control.duty import check_duty
from ..link import protocol as p
from ..link.device_clock import DeviceTimeline
from ..link.transport import LinkError, SerialLink
from .common import Diagnostics, Param, declare, spin_node
from .topics import TOPICS, humidity_msg, temperature_msg, to_stamp

PARAMS = [
    Param('port', '', 'serial device (e.g. /dev/ttyUSB0) or pyserial URL', read_only=True),
    Param('baud', 115200, 'baud rate', 1200, 4_000_000, read_only=True),
    Param('watchdog_ms', 500, 'device zeroes the PWM when commands stop this long',
          *p.WATCHDOG_MS, read_only=True),
    Param('telemetry_period_ms', 100, 'device telemetry period', *p.TELEMETRY_MS,
          read_only=True),
    Param('dead_time_ms', 200, 'zero-duty time at a polarity reversal', *p.DEAD_TIME_MS,
          read_only=True),
    Param('face_min_c', -18.0, 'face interlock, degC (inside what the face NTCs read)', -50.0,
          200.0, read_only=True),
    Param('face_max_c', 65.0, 'face interlock, degC (inside what the face NTCs read)', -50.0,
          200.0, read_only=True),
    Param('air_min_c', -10.0, 'air interlock, degC', -50.0, 100.0, read_only=True),
    Param('air_max_c', 60.0, 'air interlock, degC', -50.0, 100.0, read_only=True),
    Param('command_period_s', 0.1, 'duty command / heartbeat period', 0.01, 1.0,
          read_only=True),
    Param('autostart', False, 'configure and activate at startup (chamber_bringup; without it, '
          'drive the lifecycle from a ROS tool)', read_only=True),
    Param('sample_period_s', 1.0, 'one sample (/clock + sensor topics) each time chamber time '
          'crosses a multiple of this: the controllers\' sample time', 0.01, 3600.0,
          read_only=True),
    Param('reconnect_max_s', 2.0, 'longest wait between reconnection attempts', 0.1, 600.0,
          read_only=True),
]


class HardwareInterface(LifecycleNode):
    def __init__(self, **kwargs) -> None:
        super().__init__('hardware_interface', **kwargs)
        self.v = declare(self, PARAMS)
        self.link: SerialLink | None = None
        self.diag = Diagnostics(self)
        self.diag.set('STALE', 'unconfigured')
        self._duty = 0.0
        self._duty_t_s: float | None = None   # chamber time at which the duty arrived
        self._stale_sent = False
        self.duties_forwarded = 0
        self._entities: list = []             # what configure created, for cleanup
        self._active = False
        self._backoff = 0.5
        self._retry_at = None
        self.device = None
        self._timeline = DeviceTimeline(self.v['sample_period_s'],
                                        self.v['telemetry_period_ms'])
        self.chamber_clock = self._timeline.clock
        self.samples = 0
        self.last_telemetry = None
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        if self.v['autostart']:
            self._auto = self.create_timer(0.01, self._autostart, clock=self._steady)

    def _autostart(self) -> None:
        self._auto.cancel()
        if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
            raise LinkError(f'hardware_interface: cannot configure {self.v["port"]!r}: '
                            f'{self.diag.message}')
        self.trigger_activate()

    # --- lifecycle ------------------------------------------------------------------------
    def on_configure(self, state) -> TransitionCallbackReturn:
        v = self.v
        if v['telemetry_period_ms'] / 1000.0 > v['sample_period_s']:
            msg = (f'telemetry_period_ms {v["telemetry_period_ms"]} is longer than '
                   f'sample_period_s {v["sample_period_s"]}: the controllers would get samples '
                   'slower than their sample time')
            self.get_logger().error(msg)
            self.diag.set('ERROR', msg)
            return TransitionCallbackReturn.FAILURE
        try:
            self._connect()
        except (LinkError, ConnectionRefusedError) as exc:
            self.get_logger().error(str(exc))
            self.diag.set('ERROR', str(exc))
            return TransitionCallbackReturn.FAILURE
        pub = self.create_lifecycle_publisher
        self._air = pub(Temperature, 'air_temperature', TOPICS['air_temperature'].qos)
        self._cell = pub(Temperature, 'cell_temperature', TOPICS['cell_temperature'].qos)
        self._hum = pub(RelativeHumidity, 'humidity', TOPICS['humidity'].qos)
        self._clock_pub = pub(ClockMsg, '/clock', TOPICS['/clock'].qos)
        self._duty_sub = self.create_subscription(Float64, 'duty', self._on_duty,
                                                  TOPICS['duty'].qos)
        self._rx_timer = self.create_timer(0.01, self._drain, clock=self._steady)
        self._tx_timer = self.create_timer(self.v['command_period_s'], self._command,
                                           clock=self._steady)
        self._entities = [self._air, self._cell, self._hum, self._clock_pub, self._duty_sub,
                          self._rx_timer, self._tx_timer]
        return TransitionCallbackReturn.SUCCESS

    def _release(self) -> None:
        """Destroy what configure created (publishers, the duty subscription, the timers), so
        a second configure does not duplicate them."""
        for e in self._entities:
            if e in (self._air, self._cell, self._hum, self._clock_pub):
                self.destroy_lifecycle_publisher(e)
            elif e is self._duty_sub:
                self.destroy_subscription(e)
            else:
                self.destroy_timer(e)
        self._entities = []

    def on_activate(self, state) -> TransitionCallbackReturn:
        self._active = True
        return super().on_activate(state)

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        self._active = False
        self._duty = 0.0
        self._send_command()
        return super().on_deactivate(state)

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        self._disconnect()
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state) -> TransitionCallbackReturn:
        self._active = False
        self._duty = 0.0
        self._send_command()
        self._disconnect()
        self._release()
        return TransitionCallbackReturn.SUCCESS

    # --- link -----------------------------------------------------------------------------
    def _connect(self) -> None:
        v = self.v
        if not v['port']:
            raise LinkError('parameter port: a serial device is required')
        link = SerialLink(v['port'], v['baud'])
        try:
            self.device = link.start(**{k: v[k] for k in (
                'watchdog_ms', 'face_min_c', 'face_max_c', 'air_min_c', 'air_max_c',
                'dead_time_ms', 'telemetry_period_ms')})
        except BaseException:
            link.close()
            raise
        self.link = link
        self._backoff = 0.5
        self.get_logger().info(f'connected to {v["port"]}')
        self.diag.set('OK', f'connected to {v["port"]}')

    def _disconnect(self) -> None:
        if self.link is not None:
            self.link.close()
            self.link = None

    def _link_lost(self) -> None:
        err = self.link.error if self.link else 'link closed'
        self._disconnect()
        self._duty = 0.0          # what the watchdog applies now; never resend the old command
        self._duty_t_s = None
        self._retry_at = time.monotonic() + self._backoff
        self.get_logger().error(f'link lost ({err}); reconnecting in {self._backoff:.1f} s')
        self.diag.set('ERROR', f'link lost: {err}', link='lost')
        self.diag.publish()       # at once, not at the next 1 Hz report

    def _reconnect(self) -> None:
        try:
            self._connect()
            self._retry_at = None
        except (LinkError, ConnectionRefusedError) as exc:
            self._backoff = min(2 * self._backoff, self.v['reconnect_max_s'])
            self._retry_at = time.monotonic() + self._backoff
            self.diag.set('ERROR', f'reconnect failed: {exc}; next in {self._backoff:.1f} s')

    # --- data -----------------------------------------------------------------------------
    def _on_duty(self, msg: Float64) -> None:
        if self.link is None:
            return                # no link: the device holds zero (watchdog)
        self._duty, why = check_duty(msg.data)
        if why:
            self.get_logger().warn(f'duty from the controller: {why}')
        self._duty_t_s = self.chamber_clock.t_s
        self._stale_sent = False
        if self._active:
            self._send_command()  # at once: the duty of this sample
            self.duties_forwarded += 1

    def _fresh(self) -> bool:
        """The duty arrived within two controller periods of chamber time."""
        t = self.chamber_clock.t_s
        return (self._duty_t_s is not None and t is not None
                and t - self._duty_t_s <= 2.0 * self.v['sample_period_s'])

    def _send_command(self, enable: bool | None = None) -> None:
        """COMMAND the current duty (enabled while active, unless ``enable`` says otherwise);
        a failed write shows as a lost link at the next command tick."""
        if self.link is not None and self.link.alive:
            try:
                self.link.send(p.COMMAND, p.pack_command(
                    self._duty, self._active if enable is None else enable))
            except LinkError:
                pass

    def _command(self) -> None:
        if self.link is None:
            if self._retry_at is not None and time.monotonic() >= self._retry_at:
                self._reconnect()
            return
        if not self.link.alive:
            self._link_lost()
            return
        if not self._active or self._fresh():
            self._send_command()
        elif self._duty_t_s is not None and not self._stale_sent:
            # the controller stopped: zero, disabled, once; then silence (the device's watchdog)
            self._duty = 0.0
            self._send_command(enable=False)
            self._stale_sent = True
            msg = (f'no duty from the controller for more than '
                   f'{2 * self.v["sample_period_s"]:g} s of chamber time: zero commanded')
            self.get_logger().error(msg)
            self.diag.set('ERROR', msg)
            self.diag.publish()

    def _drain(self) -> None:
        link = self.link
        if link is None:
            return
        while True:
            try:
                f = link.frames.get_nowait()
            except queue.Empty:
                break
            if f.type == p.TELEMETRY:
                t = p.Telemetry.unpack(f.data)
                self.last_telemetry = t       # also inactive: what the device says now
                if self._active:
                    self._publish(t)
        if link.alive and time.monotonic() - link.last_rx_wall > 1.0 and link.last_rx_wall:
            self.diag.set('STALE', 'no telemetry for more than 1 s')

    def _publish(self, t: p.Telemetry) -> None:
        t_s = self._timeline.sample_time(t.device_time_ms, time.monotonic())
        if t_s is not None:
            self.samples += 1
            stamp = to_stamp(t_s)
            self._clock_pub.publish(ClockMsg(clock=stamp))
            if t.face_c:
                self._cell.publish(temperature_msg('cell_temperature', t.face_c[0], stamp=stamp))
            if t.air_c:
                self._air.publish(temperature_msg('air_temperature', t.air_c[0], stamp=stamp))
            if t.humidity == t.humidity:
                self._hum.publish(humidity_msg(t.humidity, stamp=stamp))
        link = self.link
        if self._stale_sent:
            return                # the ERROR of a silent controller stays until a duty comes
        level = 'WARN' if t.faults else 'OK'
        self.diag.set(level, f'link up, device faults {p.fault_names(t.faults)}' if t.faults
                      else 'link up', link='up', chamber_time_s=self.chamber_clock.t_s,
                      samples=self.samples,
                      duty_applied=t.duty_applied, faults=t.faults,
                      frames_rejected=link.decoder.rejected, sequence_gaps=link.lost,
                      device_rx_rejected=t.rx_rejected, device_rx_lost=t.rx_lost,
                      device_reboots=self.chamber_clock.reboots, rtt_ms=1e3 * link.rtt_s,
                      device_refusals=link.nacks, last_refusal=link.last_nack)


def main(args=None) -> int:
    return spin_node(HardwareInterface, args)
