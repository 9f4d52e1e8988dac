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
* A refused ``load_profile`` (a malformed or missing file) is a WARN on ``/diagnostics`` with the
  reason (file, line), held for ``notice_hold_s`` of wall time; the running trace plays on.
* Resume (``docs/resume.md``): ``start_profile_time_s`` (with ``start_chamber_time_s``) puts
  the profile clock where a resumed trial continues: profile time ``start_profile_time_s`` at
  chamber time ``start_chamber_time_s`` (default: the first sample's), running with the chamber
  clock from there (:meth:`~peltier_chamber.core.playback.Playback.continue_at`). A first sample
  more than two ``dt_s`` after ``start_chamber_time_s`` is a gap (hardware: the host was down,
  the device's clock kept counting): WARN on ``/diagnostics`` naming its start, end and length,
  whose values (``gap_start_s``, ``gap_end_s``, ``gap_s``, ``gap_missing_samples``) every later
  status carries. A first sample *before* ``start_chamber_time_s`` (the device rebooted and its
  clock restarted) places the profile by the host's UTC clock instead:
  ``start_profile_time_s`` + the wall time since ``start_wall_time_s``.
* Restart: with ``state_file`` the node keeps its playback's snapshot there (mode, profile
  time at a chamber time, held value, which trace; written when the profile starts, after each
  command and at the end, renamed into place); a node started when that file exists continues
  it (:meth:`~peltier_chamber.core.playback.Playback.restore`: the profile clock ran on while
  the node was down, a pause or a manual hold is kept) and wins over ``start_profile_time_s``.
  A file it cannot use (unreadable, its trace gone or changed) is a WARN and the profile
  starts afresh. ``chamber_bringup --processes`` gives the player a state file in the chamber's
  private directory, so a killed player restarted with the same command line continues.
* ``infeasible_ahead`` (std_msgs/Bool, latched, published when it changes): true while a
  segment the plan cannot follow (:func:`~peltier_chamber.core.planning.plan_profile`, the LP on
  the identified model at ``plan_ambient_c``; ``peltier-chamber plan``) overlaps the next
  ``infeasible_ahead_s`` of profile time; false in a manual hold, a pause and after the
  profile. The plan is made by a child process (``peltier-chamber plan``) when a profile is
  loaded (1-2 s for 24 h, about 25 s of CPU for 36 days), so the graph never waits for it;
  until it is ready nothing is published, and a plan that cannot be made is a WARN on
  ``/diagnostics`` naming the cause (``plan`` in its values) while the trace plays on.
  ``plan_file`` (a plan made beforehand: ``peltier-chamber plan PROFILE --json FILE``) is read
  at start instead, so the flag holds from the first sample; a plan of another trace,
  interpolation or ambient stops the node with the file and the field
  (:func:`~peltier_chamber.core.planning.read_plan`).
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import time

from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Bool, Float64
from std_srvs.srv import Trigger

from peltier_chamber_msgs.msg import ReferencePreview
from peltier_chamber_msgs.srv import LoadProfile

from ..core.errors import PeltierChamberError, is_finite_number
from ..core.planning import InfeasibleAhead, read_plan
from ..core.playback import PREVIEW_STEP_S, Mode, Playback, PreconditionParams
from ..core.profiles import INTERPOLATIONS, ProfileLimits, load_profile
from .common import CLOCK_QOS, DATA_QOS, LATCHED_QOS, Diagnostics, Param, declare, spin_node
from .ready import ReadyAnnouncer
from .topics import TOPICS, from_stamp, temperature_msg, to_ns, to_stamp

PLAN_WAIT_S = 120.0   # the start handshake waits this long at most for the profile's plan


def default_profile_path() -> str:
    from ..core.config import config_dir
    return str(config_dir() / 'profiles' / 'cold_chain_24h.csv')


_PC = PreconditionParams()      # the engine's defaults, so both run the same trial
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
          'start the profile clock precondition_lead_s later (docs/node_graph.md, '
          '"Pre-conditioning")', read_only=True),
    Param('precondition_tolerance_c', _PC.tolerance_c,
          'settled: |air - first reference| within this, °C', 0.01, 10.0, read_only=True),
    Param('precondition_hold_s', _PC.hold_s, 'settled: for this long, s', 1.0, 86400.0,
          read_only=True),
    Param('precondition_timeout_s', _PC.timeout_s,
          'announce the start anyway after this, s', 1.0, 1e6, read_only=True),
    Param('precondition_filter_s', _PC.filter_s, 'first-order filter of the air judged, s',
          0.001, 3600.0, read_only=True),
    Param('precondition_lead_s', _PC.lead_s, 'settled: the profile starts this much later, '
          'shown in reference_preview from then on (at least preview_horizon_s: no jolt of the '
          'feedforward at the start), s', 0.0, 86400.0, read_only=True),
    Param('start_profile_time_s', math.nan, 'resume: the profile time at start_chamber_time_s '
          '(NaN: a fresh start at the profile\'s beginning; docs/resume.md)', read_only=True),
    Param('start_chamber_time_s', math.nan, 'resume: the chamber time at which the profile '
          'clock reads start_profile_time_s (NaN: the first sample\'s)', read_only=True),
    Param('start_wall_time_s', math.nan, 'resume: UTC time (s since the epoch) of '
          'start_chamber_time_s, for a chamber clock that restarted (device reboot)',
          read_only=True),
    Param('state_file', '', 'keep the playback state here (written when the profile starts, '
          'after every command and at its end) and, when it exists at start, continue from it: '
          'a killed player restarted with the same command line continues its trace '
          '(chamber_bringup --processes sets it; docs/resume.md)', read_only=True),
    Param('infeasible_ahead_s', 1800.0, 'infeasible_ahead turns true this much profile time '
          'before a segment the plan cannot follow (0: no plan, not published), s', 0.0,
          86400.0, read_only=True),
    Param('plan_file', '', 'a plan made beforehand (peltier-chamber plan PROFILE --json FILE) '
          'for this profile, interpolation and plan_ambient_c: read at start, so '
          'infeasible_ahead holds from the first sample (empty: planned in a child process)',
          read_only=True),
    Param('plan_ambient_c', 20.0, 'the ambient the plan assumes (the face loop\'s '
          'neutral_face_c), °C', -50.0, 100.0, read_only=True),
    Param('notice_hold_s', 10.0, 'wall time a WARN (refused profile, resume gap) stays the '
          'diagnostics level', 0.0, 3600.0, read_only=True),
]


class ReferencePlayer(Node):
    """Wiring only: the playback is :class:`~peltier_chamber.core.playback.Playback`."""

    def __init__(self, **kwargs) -> None:
        super().__init__('reference_player', **kwargs)
        p = declare(self, PARAMS)
        self._limits = ProfileLimits(p['min_c'], p['max_c'], p['max_gap_s'])
        profile = given = load_profile(p['profile'] or default_profile_path(), self._limits)
        pc = PreconditionParams(p['precondition'], p['precondition_tolerance_c'],
                                p['precondition_hold_s'], p['precondition_timeout_s'],
                                p['precondition_filter_s'], p['precondition_lead_s'])
        interpolation = p['interpolation']
        self._fresh = (given, interpolation, pc)     # what a fresh start plays
        self._state_file = p['state_file']
        self._state_note = None             # a state file that could not be used (a WARN)
        self._restore = self._read_state(given) if self._state_file else None
        if self._restore is not None:
            profile, interpolation = self._restore['_profile'], self._restore['interpolation']
        self._state_dirty = False
        self._queued = []                   # commands before the first sample of a restart
        self.playback = Playback(profile, interpolation, pc)
        self._dt_s = p['dt_s']
        self._start = (p['start_profile_time_s'], p['start_chamber_time_s'],
                       p['start_wall_time_s'])
        if not math.isnan(self._start[0]) and not (math.isfinite(self._start[0])
                                                    and self._start[0] >= 0):
            raise PeltierChamberError(f'start_profile_time_s = {self._start[0]!r}: a profile '
                                      'time >= 0 s (or NaN: a fresh start)')
        self.gap: dict | None = None          # the resume's gap, once the first sample came
        self._notice_hold_s = p['notice_hold_s']
        self._notice: tuple[str, float] | None = None     # (WARN text, until steady time)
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
        self._ahead_s = p['infeasible_ahead_s']
        self._plan_ambient_c = p['plan_ambient_c']
        self._infeasible_pub = None
        self._plan = None                   # InfeasibleAhead, or why there is no plan
        self._plan_proc = self._plan_err = self._plan_out = None
        self._plan_for = None               # (profile, interpolation) the child plans
        self._plan_status = 'off'
        self._infeasible_last: bool | None = None
        if self._ahead_s > 0:
            self._infeasible_pub = self.create_publisher(Bool, 'infeasible_ahead', LATCHED_QOS)
            if p['plan_file'] and profile is given and interpolation == p['interpolation']:
                # refused at start, as a bad profile is
                self._plan = InfeasibleAhead(read_plan(p['plan_file'], profile,
                                                       p['interpolation'],
                                                       self._plan_ambient_c), self._ahead_s)
                self._plan_status = 'file'
                self.get_logger().info(f'plan {p["plan_file"]}: '
                                       f'{len(self._plan.segments)} infeasible segment(s)')
            else:
                # a fresh pre-conditioned start is announced lead_s ahead: the plan knows it
                # as early (a restart or a resume continues a profile that has started)
                fresh = self._restore is None and math.isnan(self._start[0])
                self._start_plan(profile, interpolation,
                                 pc.lead_s if pc.enabled and fresh else 0.0)
        self.create_subscription(Float64, 'setpoint', self._on_setpoint, DATA_QOS)
        self.create_service(Trigger, '~/pause', self._on_pause)
        self.create_service(Trigger, '~/resume', self._on_resume)
        self.create_service(LoadProfile, '~/load_profile', self._on_load)
        self._diag = Diagnostics(self)
        cycle_inputs = []               # what every sample needs (the start handshake)
        if pc.enabled:
            cycle_inputs.append(self.create_subscription(
                TOPICS['air_temperature'].msg_class, 'air_temperature', self._on_air, DATA_QOS))
            # plant_sim's word that an air reading dropped (not in the handshake: on hardware
            # nothing publishes it)
            from std_msgs.msg import Header
            self.create_subscription(Header, 'sensor_dropout', self._on_dropout, DATA_QOS)
        self._sim = self.get_parameter('use_sim_time').value
        if self._sim:
            cycle_inputs.append(self.create_subscription(ClockMsg, '/clock', self._on_clock,
                                                         CLOCK_QOS))
        else:
            self.create_timer(p['dt_s'], self._on_timer)
        # the start handshake: the plant starts once the clock reaches this node and its
        # reference (and preview) reach the loops
        # ... and, in a lockstep trial, once the plan of the profile is made (about 1 s for
        # 24 h, 25 s of CPU for 36 days): infeasible_ahead holds from the first sample, not
        # from when a trial faster than real time has long passed the first segments
        self._ready = ReadyAnnouncer(self, [(self._pub, 1)] + (
            [(self._preview_pub, 0)] if self._preview_pub is not None else []), cycle_inputs,
            also=(lambda: self._plan_proc is None or self._plan_proc.poll() is not None,
                  'the plan of the profile (infeasible_ahead)', PLAN_WAIT_S))
        self._update_diag()
        if self._state_note is not None:
            self.get_logger().warning(self._state_note)
            self._warn(self._state_note)
        self.get_logger().info(f'playing {profile.source}: {profile.t_s.size} samples, '
                               f'{profile.duration_s / 3600:.2f} h ({p["interpolation"]})')

    # --- time -------------------------------------------------------------------------------
    def _on_clock(self, msg: ClockMsg) -> None:
        self._publish_at(from_stamp(msg.clock))

    def _on_timer(self) -> None:
        self._publish_at(self.get_clock().now().nanoseconds / 1e9)

    def _on_air(self, msg) -> None:
        self._air_of(to_ns(msg.header.stamp), msg.temperature)

    def _on_dropout(self, msg) -> None:
        """An air reading plant_sim dropped: pre-conditioning judges that sample without it
        at once (it waited for the next clock, which waited for this node's reference)."""
        if msg.frame_id == 'air_temperature':
            self._air_of(to_ns(msg.stamp), math.nan)

    def _air_of(self, ns: int, air_c: float) -> None:
        self._air[ns] = air_c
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
                if air is None and t_s - self._prev_ns / 1e9 > 1.5 * self._dt_s:
                    # the clock jumped ahead (plant_sim restarted G samples on): the air of
                    # the sample before the gap will not come; waiting for it stalled the
                    # graph (the loops, missing this reference, waited stall_timeout_s)
                    air = math.nan
                elif air is None:
                    self._pending = t_s
                    return
        self._advance(t_s, air)

    def _continue(self, t_s: float) -> None:
        """The first sample of a resumed trial: the profile clock where the trial continues
        (module docstring), and the gap, if any, on /diagnostics."""
        pt, t_ref, wall = self._start
        self._start = None
        if math.isnan(pt):
            return
        self._state_dirty = True                # the resumed position is the first snapshot
        t_ref = t_s if math.isnan(t_ref) else t_ref
        restarted = t_s < t_ref - 1e-6
        if restarted:                  # the chamber clock restarted: place it by UTC time
            elapsed = max(time.time() - wall, 0.0) if math.isfinite(wall) else 0.0
            self.playback.continue_at(pt + elapsed, t_s)
            gap_s = elapsed
        else:
            self.playback.continue_at(pt, t_ref)
            gap_s = t_s - t_ref
        self._start_pub.publish(Float64(data=self.playback.profile_start_s))
        self.get_logger().info(f'resumed: profile time {pt + gap_s:.1f} s at t = {t_s:.1f} s')
        if restarted or gap_s > 2.0 * self._dt_s:
            self.gap = {'gap_start_s': t_ref, 'gap_end_s': t_s, 'gap_s': gap_s,
                        'gap_missing_samples': max(int(round(gap_s / self._dt_s)) - 1, 0),
                        'gap_profile_start_s': pt, 'gap_profile_end_s': pt + gap_s,
                        'gap_clock_restarted': restarted}
            text = (f'resumed after a gap: chamber time {t_ref:.3f} s to {t_s:.3f} s '
                    f'({gap_s:.3f} s, {self.gap["gap_missing_samples"]} samples missing); '
                    f'profile time {pt:.3f} s to {pt + gap_s:.3f} s'
                    + (' (the chamber clock restarted: placed by UTC time)' if restarted
                       else ''))
            self.get_logger().warning(text)
            self._diag.values.update({k: f'{v:.17g}' if isinstance(v, float) else v
                                      for k, v in self.gap.items()})
            self._warn(text)

    # --- restart: the state file -------------------------------------------------------------
    def _read_state(self, profile):
        """The snapshot in ``state_file`` (:meth:`Playback.snapshot`, with the wall time it was
        taken) and the profile it plays (``_profile``: this node's, or the one loaded later by
        ``~/load_profile`` when its file still holds the same samples), or None: no file, or one
        that cannot be used (why: a WARN once the node is up; the trace starts afresh)."""
        path = self._state_file
        if not os.path.exists(path):
            return None
        def number(key, low=-math.inf, none=False):
            v = snap[key]
            if v is None and none:
                return
            if not (is_finite_number(v) and v >= low):
                raise ValueError(f'{key} = {v!r}')
        try:
            with open(path) as f:
                snap = json.load(f)
            mode = Mode(snap['mode'])
            number('profile_time_s', 0.0)
            number('chamber_time_s')
            number('wall_time_s')
            number('profile_start_s', none=True)
            if mode in (Mode.PAUSED, Mode.MANUAL):
                number('hold_c')
            sha, source = snap['profile_sha256'], snap['profile']
            if snap['interpolation'] not in INTERPOLATIONS:
                raise ValueError(f'interpolation {snap["interpolation"]!r}')
            configured = snap['configured_sha256']
        except (OSError, ValueError, KeyError, TypeError) as exc:
            self._state_note = (f'state file {path}: unreadable ({exc}): the profile starts '
                                'afresh')
            return None
        if configured != profile.sha256:
            self._state_note = (f'state file {path}: of a trial of another profile (this '
                                f'node plays {profile.source}): the profile starts afresh')
            return None
        if sha != profile.sha256:
            try:
                profile = load_profile(source, self._limits)
            except (PeltierChamberError, OSError) as exc:
                profile = None
                why = str(exc)
            else:
                why = f'{source} has other samples now'
            if profile is None or profile.sha256 != sha:
                self._state_note = (f'state file {path}: its profile cannot be played again '
                                    f'({why}): the profile starts afresh')
                return None
        return dict(snap, _profile=profile)

    def _restart(self, t_s: float) -> None:
        """The first sample after a restart: the playback continues its snapshot."""
        snap, self._restore, self._start = self._restore, None, None
        try:
            pt = self.playback.restore(snap, t_s,
                                       max(time.time() - float(snap['wall_time_s']), 0.0))
        except (PeltierChamberError, ValueError, TypeError, KeyError) as exc:
            given, interpolation, pc = self._fresh
            self.playback = Playback(given, interpolation, pc)
            text = f'state file {self._state_file}: cannot be continued ({exc}): the profile starts afresh'
            self.get_logger().warning(text)
            self._warn(text)
            return
        self._start_pub.publish(Float64(data=self.playback.profile_start_s))
        self._diag.values['restarted_from'] = self._state_file
        self._state_dirty = True
        self.get_logger().info(f'restarted from {self._state_file}: {snap["profile"]} at '
                               f'profile time {pt:.1f} s ({snap["mode"]}) at t = {t_s:.1f} s')

    def _write_state(self) -> None:
        """The snapshot to ``state_file`` (a new file renamed over the old: a kill leaves
        the old one or the new one, never half of one)."""
        self._state_dirty = False
        snap = self.playback.snapshot()
        if snap is None:
            return
        snap['wall_time_s'] = time.time()
        snap['configured_sha256'] = self._fresh[0].sha256   # whose trial (the node's profile)
        tmp = f'{self._state_file}.tmp'
        try:
            with open(tmp, 'w') as f:
                json.dump(snap, f)
            os.replace(tmp, self._state_file)
        except OSError as exc:
            text = f'state file {self._state_file}: cannot be written ({exc})'
            self.get_logger().warning(text)
            self._warn(text)

    # --- the plan: infeasible_ahead ---------------------------------------------------------
    def _start_plan(self, profile, interpolation: str, lead_s: float = 0.0) -> None:
        """Plan ``profile`` (its file) in a child process (``peltier-chamber plan``, module
        docstring): it runs on another core, never holds this process's GIL, and is ended at
        once when the node stops or another profile is loaded. Its result is read as a plan
        file is (:func:`~peltier_chamber.core.planning.read_plan`): a file changed on disk
        since it was loaded gives no plan, not another trace's."""
        self._stop_plan()
        path = profile.source
        self._plan_for = (profile, interpolation)
        self._plan_status = 'planning'
        # the plan's JSON and its errors in unlinked temporary files: nothing is left behind,
        # even when this node is killed (a directory of its own was, one per start)
        self._plan_out = tempfile.TemporaryFile('w+')
        self._plan_err = tempfile.TemporaryFile('w+')
        self._plan_proc = subprocess.Popen(
            [sys.executable, '-m', 'peltier_chamber', 'plan', path,
             '--ambient', repr(self._plan_ambient_c), '--interpolation', interpolation,
             '--json', '-', '--no-trajectories', '--lead-s', repr(lead_s)],
            stdin=subprocess.DEVNULL,
            stdout=self._plan_out, stderr=self._plan_err)
        try:        # background work: the control processes of the chamber come first
            os.setpriority(os.PRIO_PROCESS, self._plan_proc.pid, 19)
        except OSError:
            pass    # it has already ended, or the system refuses: it plans at normal priority

    def _stop_plan(self) -> None:
        proc, self._plan_proc = self._plan_proc, None
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait()
        for f in (self._plan_out, self._plan_err):
            if f is not None:
                f.close()
        self._plan_out = self._plan_err = None

    def _collect_plan(self):
        """The finished plan: an InfeasibleAhead, or the reason there is none."""
        rc = self._plan_proc.returncode
        try:
            if rc == 0:
                profile, interpolation = self._plan_for
                self._plan_out.seek(0)
                return InfeasibleAhead(read_plan(f'peltier-chamber plan {profile.source}',
                                                 profile, interpolation, self._plan_ambient_c,
                                                 text=self._plan_out.read()), self._ahead_s)
            self._plan_err.seek(0)
            lines = [x for x in self._plan_err.read().splitlines() if x.strip()]
            return f'no plan: {lines[-1] if lines else f"peltier-chamber plan exit {rc}"}'
        except (OSError, PeltierChamberError) as exc:
            return f'no plan: {exc}'
        finally:
            self._stop_plan()

    def _publish_infeasible(self) -> None:
        if self._plan_proc is not None:
            if self._plan_proc.poll() is None:
                return                      # not planned yet: nothing to say
            self._plan = self._collect_plan()
        result = self._plan
        if result is None:
            return
        if isinstance(result, str):
            if self._plan_status != 'failed':
                self._plan_status = 'failed'
                self.get_logger().warning(f'{result}; infeasible_ahead is not published')
                self._warn(f'{result}; infeasible_ahead is not published')
            return
        if self._plan_status not in ('ready', 'file'):
            self._plan_status = 'ready'
            self.get_logger().info(f'plan ready: {len(result.segments)} infeasible segment(s)')
        # on the profile's clock, and during an announced lead by the time to the start; not
        # before the start is announced (it was raised from the first sample of a
        # pre-conditioning for a segment 30 min into the profile, 98 min away)
        clock = self.playback.ahead_clock_s
        flag = clock is not None and result(clock)
        if flag != self._infeasible_last:
            self._infeasible_last = flag
            self._infeasible_pub.publish(Bool(data=flag))

    def destroy_node(self) -> None:
        self._stop_plan()
        super().destroy_node()

    def _warn(self, text: str) -> None:
        """A WARN on /diagnostics at once, held for notice_hold_s of wall time."""
        self._notice = (text, time.monotonic() + self._notice_hold_s)
        self._update_diag()
        self._diag.publish()

    def _advance(self, t_s: float, air_c: float) -> None:
        pb = self.playback
        if self._restore is not None:
            self._restart(t_s)
        elif self._start is not None:
            self._continue(t_s)
        was_started = pb.profile_start_s is not None
        value = pb.advance(t_s, air_c)
        if value is None:
            return                  # the same sample twice (or time going back): publish once
        self._prev_ns = round(t_s * 1e9)
        while self._queued:     # what came before the first sample, in order, from the next
            self._queued.pop(0)()          # sample on (as every command), after the restart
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
        if self._state_file and (self._state_dirty or pb.completed_now or (
                not was_started and pb.profile_start_s is not None)):
            self._write_state()
        if self._preview_pub is not None:       # before the reference: the air loop's trigger
            m = ReferencePreview(step_s=PREVIEW_STEP_S, temperature_c=pb.preview(
                self._preview_n, PREVIEW_STEP_S).tolist())
            m.header.stamp = to_stamp(t_s)
            m.header.frame_id = 'reference'
            self._preview_pub.publish(m)
        self._pub.publish(temperature_msg('reference', value, t_s))
        if self._infeasible_pub is not None:
            self._publish_infeasible()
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
        self._command(lambda: self.playback.set_manual(v))
        self.get_logger().info(f'manual hold at {v} °C')
        self._update_diag()

    def _continuing(self) -> bool:
        """Whether the first sample will continue a trial (a restart or a resume), which would
        overwrite a command given before it."""
        return self._restore is not None or (self._start is not None
                                             and not math.isnan(self._start[0]))

    def _command(self, apply) -> bool:
        """Apply a command now, or after the first sample has placed a continued trial
        (True: queued)."""
        self._state_dirty = True
        if self._continuing():
            self._queued.append(apply)
            return True
        apply()
        return False

    def _on_pause(self, request, response):
        response.success = True
        if self._command(lambda: self.playback.pause()):
            response.message = 'pauses at the first sample, once the trial is continued there'
            return response
        response.message = f'{self.playback.mode.value}: holding {self.playback.hold_c:.3f} °C'
        self._update_diag()
        return response

    def _on_resume(self, request, response):
        response.success = True
        if self._command(lambda: self.playback.resume()):
            response.message = 'resumes at the first sample, once the trial is continued there'
            return response
        response.message = (f'{self.playback.mode.value} at {self.playback.profile_time_s:.0f} s '
                            'of the profile')
        self._update_diag()
        return response

    def _on_load(self, request, response):
        try:
            profile = load_profile(request.path, self._limits)
            self.playback.load(profile, request.interpolation or None, request.start_now)
            self._restore = self._start = None     # another trace, from its start
            self._queued.clear()
        except (PeltierChamberError, OSError) as exc:
            response.success = False
            response.message = str(exc)
            self.get_logger().warning(f'load_profile refused: {exc}')
            self._warn(f'load_profile refused: {exc}')
            return response
        self._done_pub.publish(Bool(data=False))
        self._state_dirty = True
        if self._infeasible_pub is not None:      # the new trace's plan
            self._infeasible_last = False
            self._infeasible_pub.publish(Bool(data=False))
            self._plan = None
            self._start_plan(profile, self.playback.interpolation)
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
        if self._notice is not None:
            if time.monotonic() < self._notice[1]:
                level, text = 'WARN', f'{self._notice[0]} ({text})'
            else:
                self._notice = None
        # the clock values in full (17 digits): a resume places the profile clock from them
        start = pb.profile_start_s if pb.profile_start_s is not None else math.nan
        self._diag.set(level, text, mode=mode, profile=pb.profile.source,
                       profile_start_s=f'{start:.17g}', profile_time_s=f'{pb.profile_time_s:.17g}',
                       profile_duration_s=pb.profile.duration_s, reference_c=pb.value,
                       sample_t_s=f'{pb.last_t_s:.17g}' if pb.last_t_s is not None else 'nan',
                       plan=self._plan_status)


def main(args=None) -> int:
    return spin_node(ReferencePlayer, args)
