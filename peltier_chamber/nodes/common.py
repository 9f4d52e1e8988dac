"""Shared rclpy plumbing: QoS, stamps, declared parameters, params files, diagnostics, the
node main, Ctrl-C between callbacks."""
from __future__ import annotations

import difflib
import math
import re
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy_c
from rclpy.task import Future

from .topics import (CLOCK_QOS, DATA_QOS, DIAGNOSTICS_QOS, LATCHED_QOS, NS_PER_S,  # noqa: F401
                     from_stamp, to_stamp)

RCLError = _rclpy_c.RCLError


def wall_s() -> float:
    return time.monotonic()


@dataclass(frozen=True)
class Param:
    """One declared parameter: default, description, range, unit in the name."""

    name: str
    default: object
    description: str
    lo: float | None = None
    hi: float | None = None
    read_only: bool = False


def declare(node, params: list[Param]) -> dict:
    """Declare every parameter with a descriptor; returns name -> value (after overrides)."""
    out = {}
    for p in params:
        d = ParameterDescriptor(description=p.description, read_only=p.read_only)
        if p.lo is not None and isinstance(p.default, float):
            d.floating_point_range = [FloatingPointRange(from_value=float(p.lo),
                                                         to_value=float(p.hi), step=0.0)]
        elif p.lo is not None and isinstance(p.default, int) and not isinstance(p.default, bool):
            d.integer_range = [IntegerRange(from_value=int(p.lo), to_value=int(p.hi), step=0)]
        out[p.name] = node.declare_parameter(p.name, p.default, d).value
    return out


LEVELS = {'OK': DiagnosticStatus.OK, 'WARN': DiagnosticStatus.WARN,
          'ERROR': DiagnosticStatus.ERROR, 'STALE': DiagnosticStatus.STALE}


# how bad a status is, for what a publication reports: a WARN or ERROR is an event that must be
# seen even when it lasted less than a period; OK and STALE (no input) are states
SEVERITY = {'OK': 0, 'STALE': 0, 'WARN': 1, 'ERROR': 2}


class Diagnostics:
    """Publishes one DiagnosticStatus for the node on /diagnostics about once a second of wall
    time (steady clock: simulated time may run thousands of times faster, or stand still).

    A publication reports the worst status set since the previous one: when a WARN or ERROR was
    set meanwhile and the current status is less severe (:data:`SEVERITY`), the first status of
    the worst level is published (a fault of 20 samples between two publications still reaches
    ``/diagnostics`` as ERROR), and the next publication reports the current status again.
    :attr:`level` and :attr:`message` are always the current status."""

    def __init__(self, node, period_s: float = 1.0) -> None:
        self._node = node
        self._pub = node.create_publisher(DiagnosticArray, '/diagnostics', DIAGNOSTICS_QOS)
        self._name = f'{node.get_namespace().rstrip("/")}/{node.get_name()}'
        self.level = 'STALE'
        self.message = 'starting'
        self.values: dict[str, object] = {}
        self._worst: tuple[str, str] | None = None     # since the last publication
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._timer = node.create_timer(period_s, self.publish, clock=steady)
        # heartbeat: rclpy's EventsExecutor only returns from spin_once on an event, so a steady
        # 10 Hz event keeps Ctrl-C / SIGTERM handling prompt while the graph is idle
        self._heartbeat = node.create_timer(0.1, _noop, clock=steady)

    def set(self, level: str, message: str, **values) -> None:
        self.level = level
        self.message = message
        self.values.update(values)
        if SEVERITY[level] > (SEVERITY[self._worst[0]] if self._worst else 0):
            self._worst = (level, message)

    def publish(self) -> None:
        level, message = self.level, self.message
        if self._worst is not None and SEVERITY[self._worst[0]] > SEVERITY[level]:
            level, message = self._worst
        self._worst = None
        status = DiagnosticStatus(level=LEVELS[level], name=self._name,
                                  message=message, hardware_id=self._name)
        status.values = [KeyValue(key=k, value=_fmt(v)) for k, v in self.values.items()]
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = self._node.get_clock().now().to_msg()
        self._pub.publish(arr)


def _noop() -> None:
    pass


# --- params files ---------------------------------------------------------------------------
# rcl reads ``--ros-args --params-file FILE``; a key no node declares is dropped by rclpy without
# a word (allow_undeclared_parameters is off). These helpers read the same files, so that a
# malformed file or an unknown key ends the node with one line naming the key, node and file.

def params_files(args) -> list[str]:
    """The ``--params-file`` values inside the ``--ros-args`` sections of ``args``."""
    out, in_ros, it = [], False, iter(args or [])
    for a in it:
        if a == '--ros-args':
            in_ros = True
        elif a == '--':
            in_ros = False
        elif in_ros and a == '--params-file':
            out.append(next(it, ''))
    return out


def load_params_file(path) -> dict[str, dict]:
    """``{node name pattern: {parameter: value}}`` of a ROS 2 params file, parameter names
    flattened with ``.`` as rcl does (``heating: {kp: 1}`` is ``heating.kp``), nested namespaces
    joined with ``/``. A file that rcl would refuse raises :class:`ConfigError` naming the file,
    the line and what is wrong."""
    import yaml
    from ..core.errors import ConfigError
    path = str(path)
    if not path:
        raise ConfigError('--params-file: needs a file name')
    try:
        text = Path(path).read_text(encoding='utf-8')
    except OSError as exc:
        raise ConfigError(f'params file {path}: cannot read: {exc.strerror or exc}') from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(f'params file {path}: not UTF-8 text (byte {exc.start})') from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f':{mark.line + 1}' if mark is not None else ''
        problem = getattr(exc, 'problem', None) or str(exc).splitlines()[0]
        raise ConfigError(f'params file {path}{where}: not valid YAML ({problem})') from None
    if not isinstance(data, dict) or not data:
        raise ConfigError(f'params file {path}: expected node names mapping to '
                          '"ros__parameters:" (e.g. "/**/air_loop:\n  ros__parameters:\n'
                          '    kp: 20.0")')
    out: dict[str, dict] = {}

    def nodes(mapping, prefix):
        for name, body in mapping.items():
            full = f'{prefix}/{str(name).strip("/")}' if prefix else str(name)
            if not isinstance(body, dict):
                raise ConfigError(f'params file {path}: node {full!r} maps to {body!r}, not to '
                                  '"ros__parameters:"')
            if 'ros__parameters' in body:
                params = body['ros__parameters']
                if params is None:
                    params = {}
                if not isinstance(params, dict):
                    raise ConfigError(f'params file {path}: {full}: ros__parameters must map '
                                      f'names to values, got {params!r}')
                flat: dict = {}
                _flatten(params, '', flat, path, full)
                out.setdefault(full, {}).update(flat)
                extra = sorted(set(body) - {'ros__parameters'})
                if extra:
                    raise ConfigError(f'params file {path}: {full}: unexpected key(s) {extra} '
                                      'next to ros__parameters')
            else:
                nodes(body, full)
    nodes(data, '')
    return out


def _flatten(params: dict, prefix: str, out: dict, path: str, node: str) -> None:
    from ..core.errors import ConfigError
    for k, v in params.items():
        name = f'{prefix}{k}'
        if isinstance(v, dict):
            _flatten(v, name + '.', out, path, node)
        elif v is None:
            raise ConfigError(f'params file {path}: {node}: {name} has no value')
        elif isinstance(v, list) and len({type(x) for x in v}) > 1:
            raise ConfigError(f'params file {path}: {node}: {name} = {v!r}: a list parameter '
                              'holds values of one type')
        else:
            out[name] = v


def node_pattern_matches(pattern: str, fqn: str) -> bool:
    """rcl's node-name matching in a params file: ``/**`` any number of name tokens, ``/*`` one;
    a name without a leading ``/`` is taken from the root (as rcl does).

    >>> node_pattern_matches('/**/air_loop', '/chamber/air_loop')
    True
    >>> node_pattern_matches('/*/air_loop', '/a/b/air_loop')
    False
    """
    tokens = [t for t in pattern.strip().split('/') if t]
    rx = ''.join('(/[^/]+)*' if t == '**' else '/[^/]+' if t == '*' else '/' + re.escape(t)
                 for t in tokens)
    return re.fullmatch(rx or '/', fqn) is not None


def params_for(fqn: str, loaded: dict[str, dict]) -> dict:
    """The values a params file gives the node ``fqn``: wildcard sections first, then exact ones
    (the more specific section wins, as in rcl)."""
    out: dict = {}
    hits = [p for p in loaded if node_pattern_matches(p, fqn)]
    for p in sorted(hits, key=lambda p: '*' not in p):
        out.update(loaded[p])
    return out


def check_declared(node, files=(), source: str = '') -> None:
    """Refuse a parameter given to ``node`` (params file, ``-p`` or overrides) that it does not
    declare, with the key, the node and the file: rclpy would drop it silently."""
    from ..core.errors import ConfigError
    if getattr(node, '_allow_undeclared_parameters', False):
        return
    declared = set(node._parameters)
    unknown = sorted(set(node._parameter_overrides) - declared)
    if not unknown:
        return
    fqn = node.get_fully_qualified_name()
    key = unknown[0]
    where = source
    for f in files:
        try:
            if key in params_for(fqn, load_params_file(f)):
                where = f'params file {f}'
                break
        except ConfigError:
            continue
    where = where or 'a -p argument (or parameter override)'
    close = difflib.get_close_matches(key, sorted(declared), 1)
    hint = f' (did you mean {close[0]!r}?)' if close else ''
    more = f'; also unknown: {", ".join(unknown[1:])}' if len(unknown) > 1 else ''
    raise ConfigError(f'{where}: node {fqn} has no parameter {key!r}{hint}{more}: fix or '
                      f'remove the key (the node declares {len(declared)} parameters; '
                      f'list them with "ros2 param list {fqn}")')


# --- Ctrl-C ----------------------------------------------------------------------------------
# Python's SIGINT handler raises KeyboardInterrupt in whatever Python code runs: inside a
# callback the executor (C++) catches it and logs "[FATAL] Exception in 'timers' callback" with a
# partial traceback (often numpy's). While an executor spins, the handler only notes the signal;
# spin_once raises KeyboardInterrupt after the executor's turn, outside every callback.

_SPINNING = 0
_SIGINT = {'pending': False, 'wake': Future(), 'waiting': None}


def on_stop_signal(signum, frame) -> None:
    """The handler of SIGINT (and of SIGTERM where a process wants it so): see above."""
    if _SPINNING and not _SIGINT['pending']:
        _SIGINT['pending'] = True       # raised by spin_once, between callbacks
        # ends the executor's turn: a busy EventsExecutor does not return on its timeout
        fut = _SIGINT['waiting'] or _SIGINT['wake']
        if not fut.done():
            fut.set_result(None)
        return
    raise KeyboardInterrupt             # not spinning (or a second Ctrl-C): at once


def install_sigint_handler() -> None:
    """Take over SIGINT from Python's default handler (main thread only; a custom handler or
    an ignored SIGINT is left alone)."""
    if threading.current_thread() is threading.main_thread() and \
            signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, on_stop_signal)


def spin(executor, context=None) -> None:
    """Spin until the context shuts down (SIGINT / SIGTERM raise ExternalShutdownException)."""
    ok = context.ok if context is not None else rclpy.ok
    while ok():
        spin_once(executor, 0.1, ok)


def spin_once(executor, timeout_s: float, ok, future=None) -> None:
    """One executor turn, until ``future`` completes (if given) or ``timeout_s``; a shutdown by
    signal surfaces as ExternalShutdownException, Ctrl-C as KeyboardInterrupt raised here,
    between callbacks (never inside one: see "Ctrl-C" above; Ctrl-C completes ``future``).

    (rclpy 7.1's EventsExecutor may raise a pybind11 RuntimeError instead when the context is
    shut down under it by SIGINT; that is the same shutdown.)"""
    global _SPINNING
    install_sigint_handler()
    _SPINNING += 1
    _SIGINT['waiting'] = future
    try:
        # without ``future``, one that completes only on Ctrl-C: the executor runs callbacks in
        # C++ for up to timeout_s (EventsExecutor), far fewer Python round trips than one
        # spin_once each
        executor.spin_until_future_complete(future if future is not None else _SIGINT['wake'],
                                            timeout_sec=timeout_s)
    except RuntimeError:
        if ok():
            raise
        raise ExternalShutdownException() from None
    finally:
        _SPINNING -= 1
        _SIGINT['waiting'] = None
    if _SIGINT['pending']:
        _SIGINT['pending'] = False
        if _SIGINT['wake'].done():
            _SIGINT['wake'] = Future()
        raise KeyboardInterrupt


def _fmt(v) -> str:
    if isinstance(v, float):
        return f'{v:.6g}' if math.isfinite(v) else str(v)
    return str(v)


def make_executor(context=None):
    """The executor of an in-process graph: rclpy's EventsExecutor when present (several times
    less overhead per callback), else the single-threaded one."""
    try:
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    except ImportError:  # pragma: no cover - older rclpy
        from rclpy.executors import SingleThreadedExecutor
        return SingleThreadedExecutor(context=context)


def dump_stacks_on_sigusr1() -> None:
    """``kill -USR1 PID`` prints every thread's stack to stderr (a process that does not
    stop, or seems stuck, tells where it is; the process goes on). Not where stderr is no file
    (a caller that captures it, as a test does in-process)."""
    import faulthandler
    import io
    try:
        faulthandler.register(signal.SIGUSR1, all_threads=True)
    except (io.UnsupportedOperation, AttributeError, ValueError, RuntimeError):
        pass


def shut_down(context=None) -> None:
    """``rclpy.try_shutdown`` that a Ctrl-C or SIGTERM cannot turn into a traceback.

    rclpy's signal thread shuts every context down on SIGINT. When that lands between
    ``try_shutdown``'s ``ok()`` and its ``shutdown()``, rcl refuses the second shutdown
    ("rcl_shutdown already called"): the context is down, which is what was asked. Any other
    refusal (the context still up) is raised."""
    try:
        rclpy.try_shutdown(context=context)
    except RCLError:
        if (context or rclpy.get_default_context()).ok():
            raise


def spin_node(node_factory, args=None) -> int:
    """The ``main`` of every node executable: init, spin until Ctrl-C or SIGTERM, clean up.

    Bad input ends the node with one line and exit status 2: a params file that is not valid
    YAML or not a params file (checked before rcl reads it), a parameter the node does not
    declare (:func:`check_declared`), a refused value, a lost serial link."""
    from ..cli.common import error_line
    argv = sys.argv if args is None else args
    files = params_files(argv)
    fallback = re.sub(r'(?<!^)(?=[A-Z])', '_', getattr(node_factory, '__name__', 'node')).lower()
    fallback = fallback[:-5] if fallback.endswith('_node') else fallback
    node = None
    inited = False
    dump_stacks_on_sigusr1()
    try:
        for f in files:
            load_params_file(f)
        rclpy.init(args=args)
        inited = True
        node = node_factory()
        check_declared(node, files)
        executor = make_executor()
        executor.add_node(node)
        spin(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # a configuration error: one clear line, not a traceback
        if inited and not rclpy.ok():
            # Ctrl-C (or chamber_bringup stopping it) while the node was being built: rcl's
            # own handler shut the context under the constructor; stop quietly, as later
            return 130
        line = error_line(exc) or (str(exc) if isinstance(exc, ValueError) else None)
        if line is None:
            raise
        name = node.get_name() if node is not None else fallback
        print(f'{name}: error: {line}', file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        shut_down()
    return 0
