"""The main job, ``peltier-chamber run``: bring up the graph, play the profile to its end, stop
every node, return what went over the graph (aligned samples and the tracking metrics)."""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass, replace

import numpy as np

from ..core.metrics import trial_metrics
from .bringup import ChamberSpec, InProcessChamber, ProcessChamber
from .common import make_executor


@dataclass
class GraphTrial:
    spec: ChamberSpec
    series: dict[str, np.ndarray]
    metrics: dict
    wall_s: float
    samples: int

    @property
    def steps_per_s(self) -> float:
        return self.samples / self.wall_s if self.wall_s > 0 else float('inf')


def _spin(ex, context, timeout_s: float = 0.05) -> None:
    from rclpy.executors import ExternalShutdownException
    from .common import spin_once
    try:
        spin_once(ex, timeout_s, context.ok)
    except ExternalShutdownException:  # SIGINT / SIGTERM: rclpy shut the context down
        raise KeyboardInterrupt from None


def _check(chambers) -> None:
    bad = [f for c in chambers for f in c.failed()]
    if bad:
        raise RuntimeError('; '.join(bad))


def run_graph(specs: list[ChamberSpec], *, processes: bool = False, progress: bool = False,
              timeout_s: float | None = None, discovery_timeout_s: float = 30.0,
              bags: list | None = None, storage: str = 'mcap', flush_interval_s: float = 60.0
              ) -> list[GraphTrial]:
    """Run every chamber to its end; Ctrl-C stops all nodes cleanly and re-raises."""
    import rclpy
    from rclpy.parameter import Parameter
    from .monitor import TrialMonitor
    specs = [s.resolved() for s in specs]
    expected = [s.samples for s in specs]
    context = rclpy.Context()
    rclpy.init(context=context, args=['--ros-args', '--log-level', specs[0].log_level])
    chambers, monitors, recorders = [], [], []
    try:
        ex = make_executor(context)
        for i, s in enumerate(specs):
            cli = ['--ros-args', *s.remaps()]
            tap = None
            if bags:
                from .recorder import Recorder
                rec = Recorder(namespace=s.namespace, context=context, cli_args=cli,
                               parameter_overrides=[
                                   Parameter('bag', value=str(bags[i])),
                                   Parameter('storage', value=storage),
                                   Parameter('flush_interval_s', value=float(flush_interval_s))])
                recorders.append(rec)
                ex.add_node(rec)
                tap = rec.tap          # the monitor reads the recorder's batches
            # stamps carry the sample time: no /clock subscription (one callback less a sample)
            mon = TrialMonitor(namespace=s.namespace, context=context, cli_args=cli, tap=tap)
            monitors.append(mon)
            ex.add_node(mon)
        specs = [replace(s, extra={**s.extra, 'plant_sim': {
            **s.extra.get('plant_sim', {}), 'autostart': False}}) for s in specs]
        for s in specs:
            c = ProcessChamber(s) if processes else InProcessChamber(s, context)
            chambers.append(c)
            for n in getattr(c, 'nodes', []):
                ex.add_node(n)
        # discovery: every node of every chamber is matched with this supervisor's monitor
        t0 = time.perf_counter()
        while not all(m.matched() for m in monitors):
            _spin(ex, context)
            if time.perf_counter() - t0 > discovery_timeout_s:
                raise TimeoutError(f'the chamber nodes were not discovered within '
                                   f'{discovery_timeout_s} s')
            if processes:
                _check(chambers)
        for m in monitors:
            m.start_trial()
        start = time.perf_counter()
        last_report = start
        while True:
            _spin(ex, context)
            now = time.perf_counter()
            if all(m.complete and m.count() >= n for m, n in zip(monitors, expected)):
                # the last sample's face reference / duty may still be in flight
                settle = now + 0.5
                while (now < settle and not all(
                        len(m.duty) >= n and m.count('cell_reference') >= n
                        for m, n in zip(monitors, expected))):
                    _spin(ex, context, 0.01)
                    now = time.perf_counter()
                break
            if processes:
                _check(chambers)
            if timeout_s is not None and now - start > timeout_s:
                raise TimeoutError(f'trial did not finish within {timeout_s} s of wall time '
                                   f'({[m.count() for m in monitors]} of {expected} samples)')
            if progress and now - last_report > 1.0:
                last_report = now
                done = sum(m.count() for m in monitors) / sum(expected)
                sys.stderr.write(f'\rrun: {100 * done:5.1f} %')
        wall = time.perf_counter() - start
        if progress:
            sys.stderr.write('\rrun: 100.0 %\n')
        if recorders:                # let the recorder take the messages still queued
            quiet_until = time.perf_counter() + 0.3
            while time.perf_counter() < quiet_until:
                _spin(ex, context, 0.01)
        for r in recorders:
            if r.failed:
                raise RuntimeError(f'recorder {r.get_namespace()}: {r.failed}')
        for m in monitors:
            m.drain()
            if m.tap.lost:
                raise RuntimeError(f'{m.get_namespace()}: messages lost on the graph: '
                                   f'{m.tap.lost}')
        out = []
        for s, m, n in zip(specs, monitors, expected):
            a = m.arrays()
            out.append(GraphTrial(s, a, trial_metrics(a['air_temperature'], a['reference']),
                                  wall, len(a['t_s'])))
        return out
    finally:
        for c in chambers:
            (c.stop if processes else c.destroy)()
        for m in monitors:
            m.destroy_node()
        for r in recorders:
            r.destroy_node()        # closes the bag: complete on disk
        rclpy.try_shutdown(context=context)
