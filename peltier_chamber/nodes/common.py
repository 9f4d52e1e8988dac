"""Shared rclpy plumbing: QoS, stamps, declared parameters, diagnostics, the node main."""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.task import Future

from .topics import (CLOCK_QOS, DATA_QOS, DIAGNOSTICS_QOS, LATCHED_QOS, NS_PER_S,  # noqa: F401
                     from_stamp, to_stamp)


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


class Diagnostics:
    """Publishes one DiagnosticStatus for the node on /diagnostics about once a second of wall
    time (steady clock: simulated time may run thousands of times faster, or stand still)."""

    def __init__(self, node, period_s: float = 1.0) -> None:
        self._node = node
        self._pub = node.create_publisher(DiagnosticArray, '/diagnostics', DIAGNOSTICS_QOS)
        self._name = f'{node.get_namespace().rstrip("/")}/{node.get_name()}'
        self.level = 'STALE'
        self.message = 'starting'
        self.values: dict[str, object] = {}
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._timer = node.create_timer(period_s, self.publish, clock=steady)
        # heartbeat: rclpy's EventsExecutor only returns from spin_once on an event, so a steady
        # 10 Hz event keeps Ctrl-C / SIGTERM handling prompt while the graph is idle
        self._heartbeat = node.create_timer(0.1, _noop, clock=steady)

    def set(self, level: str, message: str, **values) -> None:
        self.level = level
        self.message = message
        self.values.update(values)

    def publish(self) -> None:
        status = DiagnosticStatus(level=LEVELS[self.level], name=self._name,
                                  message=self.message, hardware_id=self._name)
        status.values = [KeyValue(key=k, value=_fmt(v)) for k, v in self.values.items()]
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = self._node.get_clock().now().to_msg()
        self._pub.publish(arr)


def _noop() -> None:
    pass


def spin(executor, context=None) -> None:
    """Spin until the context shuts down (SIGINT / SIGTERM raise ExternalShutdownException)."""
    ok = context.ok if context is not None else rclpy.ok
    while ok():
        spin_once(executor, 0.1, ok)


_NEVER = Future()


def spin_once(executor, timeout_s: float, ok) -> None:
    """One executor turn; a shutdown by signal surfaces as ExternalShutdownException.

    (rclpy 7.1's EventsExecutor may raise a pybind11 RuntimeError instead when the context is
    shut down under it by SIGINT; that is the same shutdown.)"""
    try:
        # a future that never completes: the executor runs callbacks in C++ for up to
        # timeout_s (EventsExecutor), far fewer Python round trips than one spin_once each
        executor.spin_until_future_complete(_NEVER, timeout_sec=timeout_s)
    except RuntimeError:
        if ok():
            raise
        raise ExternalShutdownException() from None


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


def spin_node(node_factory, args=None) -> int:
    """The ``main`` of every node executable: init, spin until Ctrl-C or SIGTERM, clean up."""
    rclpy.init(args=args)
    node = None
    try:
        node = node_factory()
        executor = make_executor()
        executor.add_node(node)
        spin(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # a configuration error: one clear line, not a traceback
        from rclpy.exceptions import (InvalidParameterTypeException,
                                      InvalidParameterValueException)
        from ..core.errors import PeltierChamberError
        if isinstance(exc, (PeltierChamberError, ValueError, InvalidParameterValueException,
                            InvalidParameterTypeException)):
            name = node.get_name() if node is not None else getattr(
                node_factory, '__name__', 'node')
            print(f'{name}: error: {exc}', file=sys.stderr)
            return 2
        raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
