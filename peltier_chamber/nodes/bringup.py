"""``chamber_bringup``: start a whole chamber (or several) without ``launch``.

In one process (default) every node of a chamber is created in this process and spun by one
executor; with ``--processes`` each node runs in its own OS process (``python -m
peltier_chamber.nodes NODE --ros-args ...``) and this process supervises them. Ctrl-C (SIGINT) or
SIGTERM stops every node cleanly in either mode; children that do not exit within 5 s are
terminated, then killed, so no process is left behind.

Several chambers: repeat ``--namespace``; each simulated chamber then gets its own clock topic
(``<ns>/clock``, remapped for every node of that chamber), so the chambers neither see each
other's topics nor share simulated time.
"""
from __future__ import annotations

import argparse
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

from ..core.errors import ConfigError
from ..core.trial_spec import DEFAULT, SIM_PLANTS, TrialSpec, add_trial_arguments, spec_from_args
from .common import make_executor  # noqa: F401  (the graph's executor, used by main)

NODE_MODULES = {
    'reference_player': 'reference_player',
    'air_loop': 'air_loop',
    'face_loop': 'face_loop',
    'plant_sim': 'plant_sim',
    'recorder': 'recorder',
    'hardware_interface': 'hardware_interface',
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

    def resolved(self) -> 'ChamberSpec':
        """Validate the profile (refused before anything starts) and fill the defaults."""
        path = self.profile_path
        prof = self.load_profile()
        duration = prof.duration_s if self.duration_s is None else self.duration_s
        air0 = float(prof.at(0.0, self.interpolation)) if self.initial_air_c is None \
            else self.initial_air_c
        return replace(self, profile=str(path), duration_s=duration, initial_air_c=air0)

    @property
    def dt_s(self) -> float:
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
            'reference_player': dict(sim, profile=s.profile, interpolation=s.interpolation),
            'air_loop': dict(loops),
            'face_loop': dict(loops, neutral_face_c=float(s.ambient_c)),
            'plant_sim': {'plant': s.plant, 'dt_s': s.dt_s, 'ambient_c': float(s.ambient_c), 'seed': int(s.seed),
                          'initial_air_c': float(s.initial_air_c),
                          'real_time_factor': float(s.real_time_factor),
                          'duration_s': float(s.duration_s)},
        }
        if s.load_kg:
            out['plant_sim']['load_mass_kg'] = float(s.load_kg)
        if s.plant == 'hardware':
            # the device paces the graph: hardware_interface publishes /clock from the device's
            # time (sim time for every node, as with plant_sim) and does not wait for the duty,
            # so the loops compute on each sample with the latest inputs (no lockstep)
            out['air_loop']['lockstep'] = False
            out['face_loop']['lockstep'] = False
            del out['plant_sim']
            out['hardware_interface'] = {'port': s.port, 'autostart': True,
                                         'sample_period_s': s.dt_s}
        if s.bag:
            out['recorder'] = {'bag': s.bag, 'storage': s.storage}
        for node, values in s.extra.items():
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
    return str(v)


class InProcessChamber:
    """Every node of one chamber, created in this process (add them to one executor)."""

    def __init__(self, spec: ChamberSpec, context=None) -> None:
        from rclpy.parameter import Parameter
        from .air_loop import AirLoopNode
        from .face_loop import FaceLoopNode
        from .plant_sim import PlantSim
        from .hardware_interface import HardwareInterface
        from .recorder import Recorder
        from .reference_player import ReferencePlayer
        classes = {'reference_player': ReferencePlayer, 'air_loop': AirLoopNode,
                   'face_loop': FaceLoopNode, 'plant_sim': PlantSim,
                   'hardware_interface': HardwareInterface, 'recorder': Recorder}
        self.spec = spec
        self.nodes = []
        try:
            for name, values in spec.parameters().items():
                overrides = [Parameter(k, value=v) for k, v in values.items()]
                cli = ['--ros-args', *spec.remaps()]
                self.nodes.append(classes[name](namespace=spec.namespace, context=context,
                                                parameter_overrides=overrides, cli_args=cli))
        except BaseException:
            self.destroy()
            raise

    def destroy(self) -> None:
        for n in self.nodes:
            n.destroy_node()
        self.nodes = []


def _die_with_parent() -> None:
    """In the child before exec: get SIGTERM if the supervising process dies (Linux), so even a
    SIGKILL of the supervisor leaves no node behind."""
    try:
        import ctypes
        ctypes.CDLL('libc.so.6', use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:  # pragma: no cover - not Linux
        pass


class ProcessChamber:
    """One OS process per node of one chamber."""

    def __init__(self, spec: ChamberSpec) -> None:
        self.spec = spec
        self.procs: list[subprocess.Popen] = []
        params = spec.parameters()
        if 'plant_sim' in params:
            params['plant_sim'].setdefault('start_delay_s', 1.0)
        env = dict(os.environ)
        try:
            for name, values in params.items():
                cmd = [sys.executable, '-m', 'peltier_chamber.nodes', name, '--ros-args',
                       '-r', f'__ns:={spec.namespace}', *spec.remaps()]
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


def build_parser(prog: str = 'chamber_bringup') -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=prog, description='start a whole chamber: simulated, or '
                                 'the real one with --plant hardware')
    add_chamber_arguments(ap)
    ap.add_argument('--bag', default='', help='record every topic into this bag directory '
                    '(one subdirectory per chamber when there are several), with trial.json')
    ap.add_argument('--storage', default='mcap', choices=['mcap', 'sqlite3'])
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
    ap.add_argument('--log-level', default=log_level, choices=['debug', 'info', 'warn', 'error'],
                    help=f'log level of the nodes (default {log_level})')


def specs_from_args(args) -> list[ChamberSpec]:
    port = getattr(args, 'port', '')
    if args.plant == 'hardware' and not port:
        raise ConfigError('--plant hardware needs --port DEV (the ESP32\'s serial device)')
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
    return with_clock_topics(specs)


_NAMESPACE = re.compile(r'(/[A-Za-z_][A-Za-z0-9_]*)+')


def with_recorders(specs: list[ChamberSpec], root, storage: str) -> list[ChamberSpec]:
    """chamber_bringup --bag: a recorder in each chamber; the directories are checked (refused
    before anything starts) and get their trial.json."""
    from ..recording.bag import check_writable
    dirs = bag_dirs(root, specs)
    specs = [replace(s, bag=str(d), storage=storage) for s, d in zip(specs, dirs)]
    for s, d in zip(specs, dirs):
        check_writable(d)
        write_trial_json(d, s, 'chamber_bringup ' + ' '.join(sys.argv[1:]))
    return specs


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from ..core.errors import PeltierChamberError
    try:
        specs = specs_from_args(args)
        if args.bag:
            specs = with_recorders(specs, args.bag, args.storage)
    except (PeltierChamberError, ValueError) as exc:
        print(f'chamber_bringup: error: {exc}', file=sys.stderr)
        return 2
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from .common import spin
    if args.processes:
        chambers = []
        stop = {'now': False}
        signal.signal(signal.SIGTERM, lambda *a: stop.update(now=True))
        try:
            chambers = [ProcessChamber(s) for s in specs]
            while not stop['now']:
                bad = [f for c in chambers for f in c.failed()]
                if bad:
                    print(f'chamber_bringup: {"; ".join(bad)}', file=sys.stderr)
                    return 1
                time.sleep(0.2)
        except KeyboardInterrupt:
            pass
        finally:
            for c in chambers:
                c.stop()
        return 0
    rclpy.init(args=['--ros-args', '--log-level', specs[0].log_level])
    chambers = []
    try:
        chambers = [InProcessChamber(s) for s in specs]
        ex = make_executor()
        for c in chambers:
            for n in c.nodes:
                ex.add_node(n)
        spin(ex)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (PeltierChamberError, ValueError) as exc:
        print(f'chamber_bringup: error: {exc}', file=sys.stderr)
        return 2
    finally:
        for c in chambers:
            c.destroy()
        rclpy.try_shutdown()
    return 0
