"""``chamber_bringup``: start a whole chamber (or several) without ``launch``.

In one process (default) every node of a chamber is created in this process and spun by one
executor; with ``--processes`` each node runs in its own OS process (``python -m
peltier_chamber.nodes NODE --ros-args ...``) and this process supervises them. Ctrl-C (SIGINT) or
SIGTERM stops every node cleanly in either mode; children that do not exit within 5 s are
terminated, then killed, so no process is left behind.

Several chambers: repeat ``--namespace``; each simulated chamber then gets its own clock topic
(``<ns>/clock``, remapped for every node of that chamber), so the chambers neither see each
other's topics nor share simulated time.

Before any node is created the graph is watched for up to 2 s: a chamber whose clock topic
or ``<ns>/clock`` already has a publisher, or whose namespace already holds one of its nodes, is
refused naming that publisher (another chamber or simulation on this ROS domain would corrupt
both). The process ends when every chamber's trial is complete (``--duration-h`` or the
profile's end; ``--stay`` keeps the nodes up), with a progress line per chamber on stderr.

``--params-file FILE`` (also ``--ros-args --params-file FILE``) applies a ROS 2 params file to
every node of every chamber: an option given on the command line wins over the file, the file
wins over the defaults; a key no node declares, or a section that matches no node of the
chamber, is refused naming the key, the node and the file.
"""
from __future__ import annotations

import argparse
import functools
import importlib
import math
import os
import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

from ..core.errors import ConfigError, PeltierChamberError
from ..core.trial_spec import (DEFAULT, HARDWARE_FACE_MAX_C, SIM_PLANTS, TrialSpec,
                               add_trial_arguments, kept_options_given, preview_flags_given,
                               spec_from_args)
from .common import (check_declared, load_params_file, make_executor,  # noqa: F401
                     node_pattern_matches, params_for, shut_down)

NODE_MODULES = {
    'reference_player': 'reference_player',
    'air_loop': 'air_loop',
    'face_loop': 'face_loop',
    'plant_sim': 'plant_sim',
    'recorder': 'recorder',
    'hardware_interface': 'hardware_interface',
    'alarm_node': 'alarm_node',
    'live_view': 'live_view',
}


def _lazy_main(module: str):
    def main(args=None):
        return importlib.import_module(f'peltier_chamber.nodes.{module}').main(args)
    return main


NODE_MAINS = {name: _lazy_main(mod) for name, mod in NODE_MODULES.items()}


@dataclass(frozen=True)
class ChamberSpec(TrialSpec):
    """One chamber of the graph: the trial (:class:`~peltier_chamber.core.trial_spec.TrialSpec`,
    whose defaults ``run`` and ``simulate`` share) and where it runs: namespace, clock topic,
    log level, the ESP32's port (``--plant hardware``), the bag a recorder node writes, and
    per-node parameter overrides."""

    namespace: str = '/chamber'
    clock_topic: str = '/clock'
    log_level: str = 'info'
    port: str = ''                     # --plant hardware: the ESP32's serial device
    bag: str = ''                      # chamber_bringup --bag: a recorder node in the chamber
    storage: str = 'mcap'
    extra: dict = field(default_factory=dict)   # node -> {param: value} overrides
    alarms: bool = False               # an alarm_node in the chamber (alarms.jsonl in the bag)
    on_alarm: str = ''                 # the user's command per alarm event (no shell)
    params_files: tuple = ()           # --params-file: where ``extra`` came from (messages)

    def resolved(self) -> 'ChamberSpec':
        """Validate the profile (refused before anything starts) and fill the defaults."""
        path = self.profile_path
        prof = self.load_profile()
        duration = prof.duration_s if self.duration_s is None else self.duration_s
        air0 = float(prof.at(0.0, self.interpolation)) if self.initial_air_c is None \
            else self.initial_air_c
        return replace(self, profile=str(path), duration_s=duration, initial_air_c=air0)

    @functools.cached_property
    def dt_s(self) -> float:
        """The controller set's sample time (read from the config files once per spec: the
        trial runner asks for it every turn)."""
        from ..core.config import cascade_params
        return cascade_params(self.controller_set).air.dt_s

    @property
    def samples(self) -> int:
        """Samples of the whole trial (as the offline engine counts them)."""
        return int(self.duration_s // self.dt_s) + 1

    def parameters(self) -> dict[str, dict]:
        s = self.resolved() if self.duration_s is None or self.initial_air_c is None else self
        sim = {'use_sim_time': True}
        loops = dict(sim, controller_set=s.controller_set)
        out = {
            'reference_player': dict(sim, profile=s.profile, interpolation=s.interpolation,
                                     precondition=bool(s.precondition),
                                     plan_ambient_c=float(s.ambient_c)),
            'air_loop': dict(loops, preview=bool(s.preview), neutral_face_c=float(s.ambient_c)),
            'face_loop': dict(loops, preview=bool(s.preview), neutral_face_c=float(s.ambient_c)),
            'plant_sim': {'plant': s.plant, 'dt_s': s.dt_s, 'ambient_c': float(s.ambient_c), 'seed': int(s.seed),
                          'initial_air_c': float(s.initial_air_c),
                          'real_time_factor': float(s.real_time_factor),
                          'duration_s': float(s.duration_s),
                          'duration_from_profile_start': bool(s.precondition)},
        }
        if s.load_kg:
            out['plant_sim']['load_mass_kg'] = float(s.load_kg)
        if s.plant == 'hardware':
            # the device paces the graph: hardware_interface publishes /clock from the device's
            # time (sim time for every node, as with plant_sim) and does not wait for the duty,
            # so the loops compute on each sample with the latest inputs (no lockstep)
            out['air_loop']['lockstep'] = False
            out['face_loop']['lockstep'] = False
            # the device stops at its 65 °C face limit (what its NTCs read): ask for less
            out['air_loop']['face_max_c'] = HARDWARE_FACE_MAX_C
            del out['plant_sim']
            out['hardware_interface'] = {'port': s.port, 'autostart': True,
                                         'sample_period_s': s.dt_s}
        if s.bag:
            # the graph always has a /clock (plant_sim's or the device's): wait for it
            # and its length, for the disk forecast
            out['recorder'] = {'bag': s.bag, 'storage': s.storage, 'clock_wait_s': 0.0,
                               'trial_duration_s': float(s.duration_s)}
            if 'plant_sim' in out:      # the first sample once the recorder reads every topic
                out['plant_sim']['wait_ready_nodes'] = ' '.join(n for n in out
                                                                if n != 'plant_sim')
        if s.alarms or s.on_alarm:
            out['alarm_node'] = {'use_sim_time': True, 'on_alarm': s.on_alarm,
                                 'precondition': bool(s.precondition),
                                 'alarms_file': str(Path(s.bag) / 'alarms.jsonl') if s.bag
                                 else ''}
        for node, values in s.extra.items():
            if node in out:             # a recorder's or alarm node's keys: when it is there
                out[node].update(values)
        return out

    def remaps(self) -> list[str]:
        """ROS arguments every node of this chamber gets (clock remap, log level)."""
        out = [] if self.clock_topic == '/clock' else ['-r', f'/clock:={self.clock_topic}']
        return out + ['--log-level', self.log_level]


def with_clock_topics(specs: list[ChamberSpec]) -> list[ChamberSpec]:
    """Several chambers in one graph: each gets ``<ns>/clock``."""
    if len(specs) < 2:
        return specs
    names = [s.namespace for s in specs]
    if len(set(names)) != len(names):
        raise ValueError(f'--namespace: each chamber needs its own namespace, got {names}')
    return [replace(s, clock_topic=s.namespace.rstrip('/') + '/clock') for s in specs]


def _ros_value(v) -> str:
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, float):
        if math.isnan(v):
            return '.nan'
        return repr(v)
    if isinstance(v, str) and v == '':
        return "''"               # rcl reads the value as YAML: "-p key:=" is refused
    return str(v)


def _state_dir() -> Path:
    """A private directory for the state files of reference_player and plant_sim (removed
    when the chamber stops)."""
    import tempfile
    return Path(tempfile.mkdtemp(prefix='peltier_chamber-'))


def chamber_parameters(spec: ChamberSpec, resume=None, state_dir: Path | None = None
                       ) -> dict[str, dict]:
    """Every node's parameters: ``spec.parameters()``, plus, with ``state_dir``, the state
    files of reference_player and plant_sim there (a killed player or plant_sim restarted with
    the same command continues its trace or its clock, ``docs/resume.md``), plus, for a resume (a
    :class:`~peltier_chamber.nodes.resume.ResumePlan`), the start state of the resumed trial
    (:meth:`~peltier_chamber.nodes.resume.ResumePlan.node_parameters`, its plant state
    written into the state file): one path for a chamber in one process and one process per
    node."""
    params = spec.parameters()
    state_file = None
    if state_dir is not None:
        params['reference_player']['state_file'] = str(state_dir / 'reference_player.state.json')
    if state_dir is not None and 'plant_sim' in params:
        state_file = str(state_dir / 'plant_sim.state.json')
        params['plant_sim']['state_file'] = state_file
    if resume is not None:
        if state_file is not None:
            resume.write_start_state(state_file)
        for node, values in resume.node_parameters(state_file).items():
            params[node].update(values)
    return params


class InProcessChamber:
    """Every node of one chamber, created in this process (add them to one executor);
    ``resume``: a :class:`~peltier_chamber.nodes.resume.ResumePlan` to continue."""

    def __init__(self, spec: ChamberSpec, context=None, resume=None) -> None:
        from rclpy.parameter import Parameter
        from .air_loop import AirLoopNode
        from .face_loop import FaceLoopNode
        from .plant_sim import PlantSim
        from .hardware_interface import HardwareInterface
        from .recorder import Recorder
        from .reference_player import ReferencePlayer
        from .alarm_node import AlarmNode
        classes = {'reference_player': ReferencePlayer, 'air_loop': AirLoopNode,
                   'face_loop': FaceLoopNode, 'plant_sim': PlantSim,
                   'hardware_interface': HardwareInterface, 'recorder': Recorder,
                   'alarm_node': AlarmNode}
        self.spec = spec
        self.nodes = []
        self.state_dir = _state_dir() if resume is not None and not resume.hardware else None
        try:
            for name, values in chamber_parameters(spec, resume, self.state_dir).items():
                overrides = [Parameter(k, value=v) for k, v in values.items()]
                cli = ['--ros-args', *spec.remaps()]
                node = classes[name](namespace=spec.namespace, context=context,
                                     parameter_overrides=overrides, cli_args=cli)
                self.nodes.append(node)
                check_declared(node, spec.params_files)   # rclpy drops unknown keys silently
        except BaseException:
            self.destroy()
            raise

    def destroy(self) -> None:
        for n in self.nodes:
            n.destroy_node()
        self.nodes = []
        _remove_state_dir(self)


def _remove_state_dir(chamber) -> None:
    import shutil
    if getattr(chamber, 'state_dir', None) is not None:
        shutil.rmtree(chamber.state_dir, ignore_errors=True)
        chamber.state_dir = None


def _die_with_parent() -> None:
    """In the child before exec: get SIGTERM if the supervising process dies (Linux), so even a
    SIGKILL of the supervisor leaves no node behind."""
    try:
        import ctypes
        ctypes.CDLL('libc.so.6', use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:  # pragma: no cover - not Linux
        pass


class ProcessChamber:
    """One OS process per node of one chamber; reference_player and plant_sim keep their
    state files in a private directory (a killed one restarted with the same command line
    continues its trace or its clock);
    ``resume``: a :class:`~peltier_chamber.nodes.resume.ResumePlan` to continue."""

    def __init__(self, spec: ChamberSpec, resume=None) -> None:
        self.spec = spec
        self.procs: list[subprocess.Popen] = []
        self.state_dir = _state_dir()
        try:
            params = chamber_parameters(spec, resume, self.state_dir)
        except BaseException:
            _remove_state_dir(self)
            raise
        if 'plant_sim' in params:
            # the lockstep links wait for the start handshake (nodes/ready.py); this margin is
            # for the recorder, whose subscriptions are matched from the publishers' side only
            params['plant_sim'].setdefault('start_delay_s', 1.0)
        env = dict(os.environ)
        try:
            for name, values in params.items():
                cmd = [sys.executable, '-m', 'peltier_chamber.nodes', name, '--ros-args',
                       '-r', f'__ns:={spec.namespace}', *spec.remaps()]
                for f in spec.params_files:     # first: the -p values below win over the file
                    cmd += ['--params-file', str(f)]
                for k, v in values.items():
                    cmd += ['-p', f'{k}:={_ros_value(v)}']
                self.procs.append(subprocess.Popen(cmd, env=env, preexec_fn=_die_with_parent))
        except BaseException:
            self.stop()
            raise

    def failed(self) -> list[str]:
        return [f'{p.args[3]} exited with {p.returncode}' for p in self.procs
                if p.poll() is not None and p.returncode != 0]

    def stop(self, timeout_s: float = 5.0) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        deadline = time.monotonic() + timeout_s
        for p in self.procs:
            try:
                p.wait(max(deadline - time.monotonic(), 0.1))
            except subprocess.TimeoutExpired:
                p.terminate()
                try:
                    p.wait(2.0)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
        _remove_state_dir(self)


def build_parser(prog: str = 'chamber_bringup') -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=prog, allow_abbrev=False,
                                 description='start a whole chamber: simulated, or the real one '
                                 'with --plant hardware; ends when the trial is complete')
    add_chamber_arguments(ap)
    ap.add_argument('--bag', default='', help='record every topic into this bag directory '
                    '(one subdirectory per chamber when there are several), with trial.json')
    ap.add_argument('--storage', default='mcap', choices=['mcap', 'sqlite3'])
    ap.add_argument('--params-file', action='append', default=[], metavar='FILE',
                    help='ROS 2 params file applied to every node of every chamber (also '
                    'accepted as --ros-args --params-file FILE); command-line options win')
    ap.add_argument('--stay', action='store_true',
                    help='keep the nodes up after the trial is complete (until Ctrl-C)')
    ap.add_argument('--foxglove', nargs='?', const='127.0.0.1:8765', default=None,
                    metavar='HOST:PORT', help='serve every chamber topic live to the Foxglove '
                    'app (default 127.0.0.1:8765; no authentication: keep it on localhost '
                    'and tunnel beyond, docs/live_view.md)')
    ap.add_argument('--foxglove-rate', type=float, default=10.0, metavar='HZ',
                    help='newest sample of each data topic sent this often (default 10 Hz)')
    ap.add_argument('--alarms', action='store_true', help='an alarm node in each chamber '
                    '(on by default with --bag or --on-alarm): deviation, saturation, sensor '
                    'fault, link loss, on the chamber\'s clock')
    ap.add_argument('--resume', metavar='TRIAL_DIR',
                    help='continue an interrupted trial in its folder (one chamber; with '
                    '--processes one process per node; a hardware trial continues its profile '
                    'at the wall-clock position; docs/resume.md)')
    ap.add_argument('--on-alarm', default='', metavar='CMD',
                    help='run CMD (no shell) for each alarm event, the event as JSON on stdin '
                    'and in ALARM_* variables, with a time limit and a rate limit')
    return ap


def bag_dirs(root, specs: list[ChamberSpec]) -> list[Path]:
    """The bag directory of each chamber: ``root``, or ``root/<ns>`` for several chambers."""
    root = Path(root)
    if len(specs) == 1:
        return [root]
    return [root / s.namespace.strip('/').replace('/', '_') for s in specs]


def write_trial_json(bag: Path, spec: ChamberSpec, command: str, **extra) -> None:
    """``trial.json`` next to the bag parts: how the trial was made."""
    import json
    from .. import __version__
    info = {**spec.to_json(), 'software_version': __version__, 'command': command, **extra}
    (Path(bag) / 'trial.json').write_text(json.dumps(info, indent=2) + '\n')


def add_chamber_arguments(ap: argparse.ArgumentParser, log_level: str = 'info',
                          plants=SIM_PLANTS + ('hardware',)) -> None:
    """The options of a graph trial: the trial's (:func:`add_trial_arguments`) and where it runs."""
    add_trial_arguments(ap, plants)
    ap.add_argument('--namespace', action='append', help='chamber namespace (default /chamber);'
                    ' repeat to run several chambers at once')
    if 'hardware' in plants:
        ap.add_argument('--port', default='', help='serial device of the ESP32 (--plant hardware)')
    ap.add_argument('--real-time-factor', type=float, default=DEFAULT.real_time_factor,
                    help='0: as fast as possible (default); F > 0: F times real time')
    ap.add_argument('--processes', action='store_true', help='one OS process per node')
    ap.add_argument('--plan-file', default='', metavar='FILE',
                    help='the profile\'s plan made beforehand (peltier-chamber plan PROFILE '
                    '--json FILE): infeasible_ahead from the first sample (default: the player '
                    'plans in a child process)')
    ap.add_argument('--log-level', default=log_level, choices=['debug', 'info', 'warn', 'error'],
                    help=f'log level of the nodes (default {log_level})')


def split_ros_args(argv: list[str]) -> tuple[list[str], list[str]]:
    """``(options, params files)``: the ``--ros-args ... [--]`` sections of ``argv`` taken out.
    chamber_bringup takes ``--params-file FILE`` there; anything else is refused (a remap or a
    ``-p`` for every node of the chamber has no single meaning: put it in a params file)."""
    out, files, it, in_ros = [], [], iter(argv), False
    for a in it:
        if a == '--ros-args':
            in_ros = True
        elif in_ros and a == '--':
            in_ros = False
        elif in_ros and a == '--params-file':
            f = next(it, None)
            if f is None:
                raise ConfigError('--ros-args --params-file: needs a file name')
            files.append(f)
        elif in_ros:
            raise ConfigError(f'--ros-args {a}: chamber_bringup takes only --params-file FILE '
                              'there (set parameters of a node in a params file, e.g. '
                              '"/**/air_loop: {ros__parameters: {kp: 20.0}}")')
        else:
            out.append(a)
    return out, files


def given_options(ap: argparse.ArgumentParser, argv: list[str]) -> set[str]:
    """The ``dest`` of every option that appears on the command line (allow_abbrev is off, so an
    option is its exact string or ``--opt=value``)."""
    given = set()
    for action in ap._actions:
        for opt in action.option_strings:
            if any(a == opt or a.startswith(opt + '=') for a in argv):
                given.add(action.dest)
    return given


def strict_bool(value) -> bool:
    """A params file's true / false (YAML booleans; bool('false') would be True)."""
    if isinstance(value, bool):
        return value
    raise ValueError(value)


# (node, parameter) of a params file that is a field of the trial: (field, option, dest, to field)
TRIAL_PARAMS = {
    ('reference_player', 'profile'): ('profile', '--profile', 'profile', str),
    ('reference_player', 'interpolation'): ('interpolation', '--interpolation', 'interpolation',
                                            str),
    ('plant_sim', 'plant'): ('plant', '--plant', 'plant', str),
    ('plant_sim', 'ambient_c'): ('ambient_c', '--ambient', 'ambient', float),
    ('plant_sim', 'seed'): ('seed', '--seed', 'seed', int),
    ('plant_sim', 'real_time_factor'): ('real_time_factor', '--real-time-factor',
                                        'real_time_factor', float),
    ('plant_sim', 'load_mass_kg'): ('load_kg', '--load-kg', 'load_kg', float),
    ('plant_sim', 'duration_s'): ('duration_s', '--duration-h', 'duration_h', float),
    ('plant_sim', 'initial_air_c'): ('initial_air_c', None, None, float),
    ('reference_player', 'precondition'): ('precondition', '--precondition', 'precondition',
                                           strict_bool),
}
LOOPS = ('air_loop', 'face_loop')


def apply_params_files(spec: ChamberSpec, files: list[str], given: set[str],
                       notes: list[str]) -> ChamberSpec:
    """``spec`` with the values the params files give its nodes: trial fields (profile, ambient,
    seed, ...) into the spec, where no command-line option set them (a note says which value of
    the file was not used); every other key as a parameter override of its node (unknown keys
    are refused when the node is created). A section that matches no node of the chamber is
    refused: it is a typo or a file for another graph."""
    if not files:
        return spec
    # the recorder and the alarm node too: they join the chamber with --bag / --alarms after
    # the files are read, and take their keys from the files as every node does
    nodes = list(dict.fromkeys([*spec.parameters(), 'recorder', 'alarm_node']))
    loaded = [(f, load_params_file(f)) for f in files]
    for f, sections in loaded:       # one file for simulated and hardware chambers alike
        for pattern in sections:
            if not any(node_pattern_matches(pattern, f'{spec.namespace}/{n}')
                       for n in NODE_MODULES):
                raise ConfigError(f'params file {f}: section {pattern!r} matches no node of '
                                  f'chamber {spec.namespace} ({", ".join(NODE_MODULES)}): fix '
                                  'the node name (e.g. "/**/air_loop")')
    fields_, extra = {}, {n: dict(spec.extra.get(n, {})) for n in nodes}
    for node in nodes:
        values = {}
        for _, sections in loaded:       # later files win, as with rcl
            values.update(params_for(f'{spec.namespace}/{node}', sections))
        for key, value in values.items():
            trial = TRIAL_PARAMS.get((node, key))
            if trial is None:        # controller_set too: per loop, see below
                extra[node][key] = value
                continue
            name, option, dest, conv = trial
            if dest in given or f'no_{dest}' in given:     # --precondition / --no-precondition
                notes.append(f'{option} on the command line wins over {node}.{key} = '
                             f'{value!r} of the params file')
                continue
            try:
                value = conv(value)
                unset = (name == 'duration_s' and value == 0) or (
                    name == 'initial_air_c' and math.isnan(value))   # the node's "not set"
                fields_[name] = None if unset else value
            except (TypeError, ValueError):
                what = 'true or false' if conv is strict_bool else conv.__name__
                raise ConfigError(f'params file: {node}.{key} = {value!r}: must be '
                                  f'{what}') from None
    sets = {extra[n].get('controller_set') for n in LOOPS if n in extra}
    if 'controller' not in given and len(sets) == 1 and None not in sets:
        fields_['controller_set'] = sets.pop()       # both loops: the trial's set
    elif 'controller' in given:
        for n in LOOPS:
            if n in extra and extra[n].pop('controller_set', None) is not None:
                notes.append(f'--controller on the command line wins over {n}.controller_set '
                             'of the params file')
    reset = {}
    if 'profile' in fields_:         # another profile: its own duration and first reference
        if 'duration_s' not in fields_ and 'duration_h' not in given:
            reset['duration_s'] = None
        if 'initial_air_c' not in fields_:
            reset['initial_air_c'] = None
    try:
        out = replace(spec, **{**reset, **fields_}, extra={n: v for n, v in extra.items() if v},
                      params_files=tuple(files))
    except ConfigError as exc:
        raise ConfigError(f'params file {", ".join(files)}: {exc}') from None
    return out.resolved()


def warn_duration(specs: list[ChamberSpec], prog: str) -> None:
    """A trial longer than its profile (``--duration-h``, or a params file's
    ``plant_sim.duration_s``), a profile beyond the chamber's authority: one warning line on
    stderr per trial and profile, named ``prog`` (a new trial's; a resume keeps the trial's
    length)."""
    said = set()
    for s in specs:
        profile = s.load_profile()
        for warning in (s.duration_warning(profile, "--duration-h, or a params file's "
                                           'plant_sim.duration_s'),
                        s.authority_warning(profile)):
            if warning and warning not in said:
                said.add(warning)
                print(f'{prog}: warning: {warning}', file=sys.stderr, flush=True)


def specs_from_args(args) -> list[ChamberSpec]:
    """The chambers of parsed bringup / run options, resolved (profiles validated)."""
    port = getattr(args, 'port', '')
    if args.plant == 'hardware' and not port:
        raise ConfigError('--plant hardware needs --port DEV (the ESP32\'s serial device)')
    if args.plant == 'hardware':
        check_port(port)
    names = args.namespace or [ChamberSpec.namespace]
    trial = spec_from_args(args)
    base = ChamberSpec(**trial.to_json(), log_level=args.log_level, port=port)
    specs = []
    for n in names:
        n = n if n.startswith('/') else '/' + n
        if not _NAMESPACE.fullmatch(n):
            raise ConfigError(f'--namespace {n!r}: a ROS namespace (/name or /a/b: letters, '
                              'digits and underscores, no empty or leading-digit parts)')
        specs.append(replace(base, namespace=n).resolved())
    plan_file = getattr(args, 'plan_file', '')
    if plan_file:
        specs = [with_plan_file(s, plan_file) for s in specs]
    return with_clock_topics(specs)


def with_plan_file(spec: ChamberSpec, path: str) -> ChamberSpec:
    """``--plan-file``: the reference player's ``plan_file``, checked here against the trial
    (refused before anything starts, with the file and the field) and again by the node."""
    from ..core.planning import read_plan
    path = os.path.abspath(path)
    try:
        read_plan(path, spec.load_profile(), spec.interpolation, float(spec.ambient_c))
    except PeltierChamberError as exc:
        raise ConfigError(f'--plan-file: {exc}') from None
    player = {**spec.extra.get('reference_player', {}), 'plan_file': path}
    return replace(spec, extra={**spec.extra, 'reference_player': player})


def refuse_plan_file_with_resume(args) -> None:
    """``--resume`` with ``--plan-file`` (``run`` and ``chamber_bringup``): refused, the resumed
    player plans its trace in a child process."""
    if getattr(args, 'plan_file', ''):
        raise ConfigError(f'--resume {args.resume}: --plan-file cannot be used with a resume '
                          '(the resumed player plans its trace in a child process)')


def check_port(port: str) -> None:
    """Refuse a serial device that is not there or not ours before any node starts (a
    pyserial URL such as ``socket://`` or ``loop://`` is left to the link)."""
    if '://' in port:
        return
    if not os.path.exists(port):
        raise ConfigError(f'--port {port}: no such device (is the ESP32 plugged in? see '
                          '"ls /dev/ttyACM* /dev/ttyUSB*")')
    if not os.access(port, os.R_OK | os.W_OK):
        raise ConfigError(f'--port {port}: permission denied (add yourself to the group that '
                          f'owns it, e.g. "sudo usermod -aG dialout $USER", then log in again)')


_NAMESPACE = re.compile(r'(/[A-Za-z_][A-Za-z0-9_]*)+')


def with_recorders(specs: list[ChamberSpec], root, storage: str, made: list | None = None
                   ) -> list[ChamberSpec]:
    """chamber_bringup --bag: a recorder in each chamber; every directory is checked first
    (refused before anything starts), then each gets its trial.json. Directories this call
    creates are appended to ``made`` (removed again if the start fails)."""
    from ..recording.bag import check_writable, space_warnings
    dirs = bag_dirs(root, specs)
    specs = [replace(s, bag=str(d), storage=storage) for s, d in zip(specs, dirs)]
    for d in [Path(root), *dirs]:
        first = None                  # the outermost directory that does not exist yet
        while not d.exists() and d != d.parent:
            first, d = d, d.parent
        if made is not None and first is not None and first not in made:
            made.append(first)
    try:
        for d in dirs:
            check_writable(d)
        # told now, and alarmed by the recorder in time; chambers on one disk count together
        for warning in space_warnings([(d, s.samples, storage) for s, d in zip(specs, dirs)]):
            print(f'chamber_bringup: warning: {warning}', file=sys.stderr, flush=True)
        from .resume import record_start
        for s, d in zip(specs, dirs):
            command = 'chamber_bringup ' + ' '.join(sys.argv[1:])
            write_trial_json(d, s, command)
            record_start(d, command)          # trial.json's starts: this one, then each resume
    except BaseException:
        remove_made(made or [])
        raise
    return specs


def remove_made(made: list) -> None:
    """Remove the bag directories a failed start created (nothing half-made is left)."""
    import shutil
    for d in reversed(made):
        shutil.rmtree(d, ignore_errors=True)
    made.clear()


# --- the graph as it is before this chamber starts ---------------------------------------------

def busy_clocks(node, specs: list[ChamberSpec], wait_s: float = 1.0, spin=None) -> list[str]:
    """Why each chamber cannot start here: a publisher on its clock topic or ``<ns>/clock``, or
    one of its nodes already in its namespace. The graph is watched for ``wait_s`` of wall time
    (discovery of the processes already running), ending early at the first finding."""
    deadline = time.monotonic() + wait_s
    while True:
        found, unnamed = [], False
        running = {(ns.rstrip('/') or '') + '/' + n
                   for n, ns in node.get_node_names_and_namespaces()}
        for s in specs:
            ns = s.namespace.rstrip('/')
            for topic in dict.fromkeys([s.clock_topic, ns + '/clock']):
                pubs = sorted(_endpoint_node(i) for i in node.get_publishers_info_by_topic(topic))
                unnamed = unnamed or 'a node not yet discovered' in pubs
                if pubs:
                    found.append(f'{topic} already has a publisher ({", ".join(pubs)})')
            mine = sorted(f'{ns}/{n}' for n in s.parameters() if f'{ns}/{n}' in running)
            if mine:
                found.append(f'namespace {s.namespace} already has {", ".join(mine)}')
        if (found and not unnamed) or time.monotonic() >= deadline:
            return list(dict.fromkeys(found))
        if spin is not None:
            spin(0.05)
        else:
            time.sleep(0.05)


def _endpoint_node(info) -> str:
    if info.node_name.startswith('_NODE_'):    # the endpoint is known before its node's name
        return 'a node not yet discovered'
    return f'{info.node_namespace.rstrip("/")}/{info.node_name}'


# how long chamber_bringup watches the graph before it starts (ends early at a finding): the
# discovery of the processes already on the domain, a few hundred ms on an idle machine
GRAPH_WATCH_S = 2.0


def refuse_busy(context, specs: list[ChamberSpec], wait_s: float | None = None) -> None:
    """Raise :class:`ConfigError` when :func:`busy_clocks` finds anything (before any node of
    the chambers exists)."""
    import os
    from rclpy.node import Node
    probe = Node(f'chamber_bringup_probe_{os.getpid()}', context=context, enable_rosout=False,
                 start_parameter_services=False)
    try:
        found = busy_clocks(probe, specs, GRAPH_WATCH_S if wait_s is None else wait_s)
    finally:
        probe.destroy_node()
    if found:
        dom = os.environ.get('ROS_DOMAIN_ID', '0')
        raise ConfigError(f'{"; ".join(found)}: another chamber or simulation runs on ROS '
                          f'domain {dom}, and a second clock would corrupt both: stop it, or '
                          'start this one with another ROS_DOMAIN_ID')


class ChamberWatch:
    """What the bringup process knows of each chamber while it runs: ``trial_complete``
    (latched) and the air loop's diagnostics (simulated time = the status's stamp, samples), for
    the progress lines and the end of the process. A few messages a second, not one a sample."""

    def __init__(self, node, specs: list[ChamberSpec], stream=None, tty: bool | None = None,
                 clock=time.monotonic) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from std_msgs.msg import Bool
        from .topics import DIAGNOSTICS_QOS, LATCHED_QOS, from_stamp
        self.specs = specs
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty() if tty is None else tty
        self.clock = clock
        self.complete = {s.namespace: False for s in specs}
        self.t_s = {s.namespace: 0.0 for s in specs}
        self.samples = {s.namespace: 0 for s in specs}
        self._first = {}
        self._decile = {s.namespace: 0 for s in specs}
        self._last_line = -math.inf if self.tty else clock()
        self.start = clock()
        self.lines: list[str] = []
        real_time = any(s.plant == 'hardware' or s.real_time_factor > 0 for s in specs)
        # a terminal: one live line per second (10 s on real time); else a line per 10 % (and
        # every 10 min on real time)
        self.period_s = (10.0 if real_time else 1.0) if self.tty else (
            600.0 if real_time else math.inf)
        names = {f'{s.namespace.rstrip("/")}/air_loop': s.namespace for s in specs}
        players = {f'{s.namespace.rstrip("/")}/reference_player': s for s in specs}
        hw = {s.namespace: s.plant == 'hardware' for s in specs}
        self.profile_time_s = {s.namespace: -math.inf for s in specs}
        self._plan = None
        self.gap: dict | None = None

        def on_diag(msg):
            for st in msg.status:
                sp = players.get(st.name)
                if sp is not None:
                    self._on_player(sp, {kv.key: kv.value for kv in st.values})
                ns = names.get(st.name)
                if ns is not None:
                    if not hw[ns]:
                        self.t_s[ns] = max(self.t_s[ns], from_stamp(msg.header.stamp))
                    for kv in st.values:
                        if kv.key == 'samples':
                            self.samples[ns] = int(kv.value)
                            self._first.setdefault(ns, (self.samples[ns], clock()))
        node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, DIAGNOSTICS_QOS)
        # a busy EventsExecutor does not return on its timeout: a steady 10 Hz wake-up ends the
        # supervisor's turn, so progress and the end of the trial are seen while samples flow
        from rclpy.clock import Clock, ClockType
        from rclpy.task import Future
        self._future = Future
        self._wake = Future()
        node.create_timer(0.1, self._on_wake, clock=Clock(clock_type=ClockType.STEADY_TIME))
        for s in specs:
            node.create_subscription(Bool, f'{s.namespace.rstrip("/")}/trial_complete',
                                     lambda m, ns=s.namespace: self._done(ns, m.data),
                                     LATCHED_QOS)

    def watch_gap(self, plan) -> None:
        """A resume: record the gap the reference player reports (hardware) in trial.json."""
        self._plan = plan

    def _on_player(self, spec: ChamberSpec, values: dict) -> None:
        try:
            pt = float(values.get('profile_time_s', 'nan'))
        except ValueError:
            pt = math.nan
        if math.isfinite(pt) and values.get('mode') in ('profile', 'complete'):
            ns = spec.namespace
            self.profile_time_s[ns] = max(self.profile_time_s[ns], pt)
            if spec.plant == 'hardware':     # the chamber's clock is the device's uptime
                self.t_s[ns] = max(self.t_s[ns], min(pt, spec.duration_s))
        if self._plan is not None and self.gap is None:
            from .resume import gap_from_values
            self.gap = gap_from_values(values)
            if self.gap is not None:
                self.save_gap()
                g = self.gap
                self.stream.write(f'chamber_bringup: resumed after a gap of '
                                  f'{g["length_s"]:.1f} s (chamber time {g["start_s"]:.1f} to '
                                  f'{g["end_s"]:.1f} s, {g["missing_samples"]} samples '
                                  'missing)\n')

    def save_gap(self) -> None:
        if self._plan is not None and self.gap is not None:
            try:
                self._plan.record_gap(self.gap)
            except (OSError, ValueError):
                pass

    def _on_wake(self) -> None:
        if not self._wake.done():
            self._wake.set_result(None)

    def wake_future(self):
        """The future the supervisor spins on (completed at 10 Hz of steady time)."""
        if self._wake.done():
            self._wake = self._future()
        return self._wake

    def _done(self, ns: str, data: bool) -> None:
        if data and not self.complete[ns]:
            self.complete[ns] = True
            s = next(s for s in self.specs if s.namespace == ns)
            self.t_s[ns] = max(self.t_s[ns], s.duration_s)

    def finished(self) -> bool:
        """Every chamber's trial is complete: ``trial_complete`` (simulation) or the chamber's
        clock at the trial's duration (hardware, which has no end of its own)."""
        for s in self.specs:     # hardware: the profile clock (the device's runs from boot)
            if s.plant == 'hardware' and self.profile_time_s[s.namespace] >= s.duration_s:
                self.complete[s.namespace] = True
        return all(self.complete.values())

    def _trial_t(self, s: ChamberSpec) -> float:
        """Where the trial is: the chamber's time, or for a pre-conditioned chamber its
        profile's time (0 while it pre-conditions: the duration is the profile's)."""
        if s.precondition and s.plant != 'hardware':
            pt = self.profile_time_s[s.namespace]
            if self.complete[s.namespace]:
                return s.duration_s
            return max(pt, 0.0) if math.isfinite(pt) else 0.0
        return self.t_s[s.namespace]

    def line(self, s: ChamberSpec) -> str:
        from .trial import format_duration
        ns = s.namespace
        t, total = self._trial_t(s), max(s.duration_s, 1e-9)
        k0, w0 = self._first.get(ns, (0, self.start))
        wall = self.clock() - w0
        rate = (self.samples[ns] - k0) / wall if wall > 0 else 0.0
        sim_rate = rate * s.dt_s
        eta = (total - t) / sim_rate if sim_rate > 0 else math.inf
        state = 'complete' if self.complete[ns] else f'ETA {format_duration(eta)}'
        if (s.precondition and not self.complete[ns]
                and not math.isfinite(self.profile_time_s[ns])):
            state = ('pre-conditioning (the profile starts 20 min after the air has settled: '
                     'precondition_lead_s)')
        return (f'{ns}: {min(100.0, 100.0 * t / total):5.1f} %  t = {format_duration(t)} of '
                f'{format_duration(total)}  {rate:,.0f} samples/s  {state}')

    def update(self, final: bool = False) -> None:
        now = self.clock()
        due = now - self._last_line >= self.period_s
        deciles = {s.namespace: int(10 * self._trial_t(s) / max(s.duration_s, 1e-9))
                   for s in self.specs}
        new_decile = any(deciles[n] > self._decile[n] for n in deciles)
        if final and not self.tty and not new_decile and self.lines and all(
                d >= 10 for d in deciles.values()):
            return                     # the 100 % line is out already
        if not (due or final or (not self.tty and new_decile)):
            return
        self._last_line = now
        self._decile.update(deciles)
        text = 'chamber_bringup: ' + ' | '.join(self.line(s) for s in self.specs)
        self.lines.append(text)
        if self.tty:
            self.stream.write('\r' + text + '\x1b[K' + ('\n' if final else ''))
        else:
            self.stream.write(text + '\n')
        self.stream.flush()


def main(argv=None) -> int:
    """``chamber_bringup``: exit 0 when every trial is complete or on Ctrl-C / SIGTERM, 2 on bad
    input (one line, nothing started, no bag folder left; with ``--processes`` also when a node
    process refused its input), 1 when a node process died otherwise."""
    from ..cli.common import error_line
    from .common import dump_stacks_on_sigusr1
    dump_stacks_on_sigusr1()
    argv = list(sys.argv[1:] if argv is None else argv)
    made: list = []
    try:
        argv, ros_files = split_ros_args(argv)
        ap = build_parser()
        args = ap.parse_args(argv)
        files = [*args.params_file, *ros_files]
        given = given_options(ap, argv)
        notes: list[str] = []
        specs = [apply_params_files(s, files, given, notes) for s in specs_from_args(args)]
        for n in notes:
            print(f'chamber_bringup: note: {n}', file=sys.stderr)
        if args.on_alarm:
            import shlex
            import shutil
            argv0 = shlex.split(args.on_alarm)[:1]
            if not argv0 or shutil.which(argv0[0]) is None:
                raise ConfigError(f'--on-alarm {args.on_alarm!r}: {argv0[0] if argv0 else ""!r} '
                                  'is not an executable on PATH')
        specs = [replace(s, alarms=bool(args.alarms or args.bag or args.on_alarm),
                         on_alarm=args.on_alarm) for s in specs]
        if args.foxglove is not None:
            from .live_view import parse_host_port
            args.foxglove_at = parse_host_port(args.foxglove)
            if not (0.1 <= args.foxglove_rate <= 1000.0):
                raise ConfigError(f'--foxglove-rate {args.foxglove_rate:g}: 0.1-1000 Hz')
        args.resume_plan = None
        if args.resume:
            specs = _resume_specs(args, ap, argv, specs)
        else:
            warn_duration(specs, 'chamber_bringup')
            if args.bag:
                specs = with_recorders(specs, args.bag, args.storage, made)
        rc = _run(args, specs, made)
        if rc:
            remove_made(made)
        return rc
    except KeyboardInterrupt:
        remove_made(made)
        return 0
    except Exception as exc:
        line = error_line(exc) or (str(exc) if isinstance(exc, ValueError) else None)
        if line is None:
            raise
        remove_made(made)
        print(f'chamber_bringup: error: {line}', file=sys.stderr)
        return 2


def _resume_specs(args, ap, argv, specs: list[ChamberSpec]) -> list[ChamberSpec]:
    """``--resume DIR``: the interrupted trial's chamber, recording into its own folder (new
    parts appended), refused in one line with nothing changed when it cannot be resumed."""
    from .resume import plan_resume
    given = given_options(ap, argv)
    for flag, bad in (('--bag', args.bag), ('--namespace', len(specs) > 1)):
        if bad:
            raise ConfigError(f'--resume {args.resume}: {flag} cannot be used with a resume '
                              '(the trial folder is the bag; one chamber)')
    refuse_plan_file_with_resume(args)
    s = specs[0]
    # the other trial options the command gave: a resume continues the trial as it was made
    also = {**kept_options_given(s, lambda _, dest: dest in given), **preview_flags_given(args)}
    plan = plan_resume(args.resume, profile=args.profile or None,
                       controller_set=s.controller_set if 'controller' in given else None,
                       plant=s.plant if 'plant' in given else None, given=also)
    port = plan.spec.port
    if plan.hardware:
        port = s.port if 'port' in given else plan.spec.port    # the device may have moved
        if not port:
            raise ConfigError(f'--resume {args.resume}: a hardware trial: --port DEV (the '
                              'ESP32\'s serial device)')
        check_port(port)
    plan.record('chamber_bringup ' + ' '.join(argv))
    args.resume_plan = plan
    from ..recording.bag import space_warning
    warning = space_warning(args.resume, plan.samples_left, plan.spec.storage)
    if warning:                       # the rest of the trial, on the disk as it is now
        print(f'chamber_bringup: warning: {warning}', file=sys.stderr, flush=True)
    # a resume continues a trial that had its start: the alarms are armed from its first
    # sample (a restart every hour or two must not keep them blocked); one that pre-conditions
    # again keeps the start's blocking
    extra = {**plan.spec.extra, 'recorder': {'append': True}}
    if not plan.preconditioning:
        extra['alarm_node'] = {**plan.spec.extra.get('alarm_node', {}), 'start_block_s': 0.0}
    if plan.hardware:
        extra['hardware_interface'] = {**extra.get('hardware_interface', {}), 'port': port}
    return [replace(plan.spec, bag=str(args.resume), log_level=s.log_level,
                    real_time_factor=s.real_time_factor, alarms=True, on_alarm=s.on_alarm,
                    port=port, extra=extra)]


def _run(args, specs: list[ChamberSpec], made: list) -> int:
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node
    from .common import spin_once
    context = rclpy.Context()
    # no rclpy signal handler: Ctrl-C is noted and raised between callbacks (common.spin_once),
    # with the context still up, so every node (a recorder too) closes cleanly
    rclpy.init(context=context, args=['--ros-args', '--log-level', specs[0].log_level])
    from .common import on_stop_signal
    chambers, watcher, view, watch = [], None, None, None
    last_word = None
    # SIGTERM as Ctrl-C: raised between callbacks, ending even a busy executor's turn
    old_term = signal.signal(signal.SIGTERM, on_stop_signal)
    try:
        refuse_busy(context, specs)
        watcher = Node(f'chamber_bringup_{os.getpid()}', context=context)  # unique on the domain
        ex = make_executor(context)
        ex.add_node(watcher)
        watch = ChamberWatch(watcher, specs)
        plan = getattr(args, 'resume_plan', None)
        if plan is not None:            # plant state and profile clock where the trial stopped
            watch.watch_gap(plan)
        if args.processes:
            chambers = [ProcessChamber(s, resume=plan) for s in specs]
        else:
            chambers = [InProcessChamber(s, context, resume=plan) for s in specs]
            if plan is not None:
                plan.check_nodes(chambers[0].nodes)
                plan.check_recorder(next(n for n in chambers[0].nodes
                                         if n.get_name() == 'recorder'))
            for c in chambers:
                for n in c.nodes:
                    ex.add_node(n)
        if args.foxglove is not None:       # in this process in both modes (docs/live_view.md)
            from rclpy.parameter import Parameter
            from .live_view import LiveView
            host, port = args.foxglove_at
            view = LiveView(context=context, parameter_overrides=[
                Parameter('host', value=host), Parameter('port', value=port),
                Parameter('max_rate_hz', value=float(args.foxglove_rate)),
                Parameter('namespaces', value=[s.namespace for s in specs]),
                Parameter('duration_s', value=float(specs[0].duration_s))])
            ex.add_node(view)
            print(f'chamber_bringup: live view on ws://{host}:{view.port} (Foxglove: Open '
                  'connection -> Foxglove WebSocket)', file=sys.stderr)
        while context.ok():
            spin_once(ex, 0.1, context.ok, future=watch.wake_future())
            if made and any(watch.samples.values()):
                made.clear()          # the trial runs: its bag folders are kept from now on
            bad = [f for c in chambers for f in getattr(c, 'failed', lambda: [])()]
            if bad:
                codes = {p.returncode for c in chambers for p in getattr(c, 'procs', [])
                         if p.poll() is not None and p.returncode != 0}
                # said once the other processes have stopped: the last line the user reads
                last_word = f'chamber_bringup: {"; ".join(bad)}'
                return 2 if codes == {2} else 1     # 2: a node refused its input
            watch.update()
            if watch.finished() and not args.stay:
                watch.update(final=True)
                print('chamber_bringup: every trial is complete: stopping', file=sys.stderr)
                break
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for c in chambers:
            c.destroy() if isinstance(c, InProcessChamber) else c.stop()
        if view is not None:
            view.destroy_node()
        if watch is not None:
            watch.save_gap()         # again, after the recorder's last trial.json update
        if watcher is not None:
            watcher.destroy_node()
        shut_down(context)
        signal.signal(signal.SIGTERM, old_term)
        if last_word:
            print(last_word, file=sys.stderr)
    return 0
