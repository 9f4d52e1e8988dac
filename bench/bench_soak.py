"""Soak benchmark: a long trial through the ROS graph, lockstep, recorded (a figure, not a test).

Plays the bundled 36-day cold-chain trace (``config/profiles/cold_chain_36d.csv``) for
``--days`` simulated days through ``run_graph`` (the graph of ``peltier-chamber run``: four nodes,
the recorder and the constant-memory monitor; ``--processes``: one OS process per node) and
prints, at every simulated day, the resident memory (VmRSS) of every process of the trial, then:
messages lost (the taps' sequence gaps, and each topic's message count in the parts' metadata
against the samples), parts written and whether each part opens in ``rosbags`` and in the MCAP
reader, and the wall time. Targets (``docs/unattended.md``): growth after day 1 <= 20 MB per
process, 0 messages lost, every part readable.

Usage: python bench/bench_soak.py [--days 36] [--processes] [--bag DIR] [--keep]
"""
import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 100))
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

from peltier_chamber.core.config import config_dir  # noqa: E402
from peltier_chamber.nodes.bringup import ChamberSpec  # noqa: E402
from peltier_chamber.nodes.topics import CLOCK_QOS, DATA_QOS, TOPICS  # noqa: E402
from peltier_chamber.nodes.trial import format_duration, run_graph  # noqa: E402


def rss_mib(pid: int) -> float:
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float('nan')


class DayTracker:
    """A progress object for run_graph: a row of RSS figures at every simulated day."""

    def __init__(self, dt_s: float, total: int) -> None:
        self.dt_s = dt_s
        self.total = total
        self.pids = {'trial': os.getpid()}
        self.rows = []                       # (day, wall_s, {name: MiB})
        self.start = time.perf_counter()
        self.next_day = 0
        self.last_print = 0.0

    def started(self, chambers) -> None:
        for c in chambers:
            for p in getattr(c, 'procs', []):
                self.pids[p.args[3]] = p.pid

    def _row(self, day: float) -> None:
        mem = {name: rss_mib(pid) for name, pid in self.pids.items()}
        wall = time.perf_counter() - self.start
        self.rows.append((day, wall, mem))
        print(f'day {day:6.2f}  wall {format_duration(wall)}  '
              + '  '.join(f'{k} {v:7.1f} MiB' for k, v in mem.items()), flush=True)

    def update(self, done: int, mae_c: float) -> None:
        day = done * self.dt_s / 86400.0
        if day >= self.next_day:
            self._row(day)
            self.next_day = int(day) + 1

    def close(self, done: int, mae_c: float) -> None:
        self._row(done * self.dt_s / 86400.0)


def check_parts(bag: Path, samples: int) -> tuple[int, list[str], dict]:
    """Parts, problems (unreadable parts), messages per topic from the metadata."""
    import yaml
    from mcap.reader import make_reader
    from rosbags.rosbag2 import Reader
    parts = sorted(p for p in bag.glob('part_*'))
    problems, counts = [], {}
    for p in parts:
        meta = p / 'metadata.yaml'
        if not meta.is_file():
            problems.append(f'{p.name}: no metadata.yaml')
            continue
        try:
            with Reader(p) as r:
                for c in r.connections:
                    counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
        except Exception as exc:  # noqa: BLE001 - a figure, report any failure
            problems.append(f'{p.name}: rosbags: {exc}')
        for f in p.glob('*.mcap'):
            try:
                with open(f, 'rb') as fh:
                    make_reader(fh).get_summary()
            except Exception as exc:  # noqa: BLE001
                problems.append(f'{f.name}: mcap: {exc}')
        yaml.safe_load(meta.read_text())
    return len(parts), problems, counts


def per_sample_topics(ns: str) -> set[str]:
    """The recorded topics of the table that carry one message a sample: the data topics and
    /clock, not ``setpoint`` (any ROS tool, when it will) nor the latched, on-change, alarm and
    diagnostics topics."""
    return {t.name if t.name.startswith('/') else f'{ns.rstrip("/")}/{t.name}'
            for t in TOPICS.values()
            if t.recorded and t.qos in (DATA_QOS, CLOCK_QOS) and t.name != 'setpoint'}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--days', type=float, default=36.0)
    ap.add_argument('--processes', action='store_true')
    ap.add_argument('--bag', help='bag directory (default: a temporary one, removed after)')
    ap.add_argument('--keep', action='store_true', help='keep the temporary bag')
    ap.add_argument('--flush-interval-s', type=float, default=60.0)
    args = ap.parse_args()
    spec = ChamberSpec(profile=str(config_dir() / 'profiles' / 'cold_chain_36d.csv'),
                       duration_s=args.days * 86400.0, log_level='warn').resolved()
    tmp = None
    if args.bag:
        bag = Path(args.bag)
    else:
        tmp = Path(tempfile.mkdtemp(prefix='soak-'))
        bag = tmp / 'bag'
    tracker = DayTracker(spec.dt_s, spec.samples)
    print(f'soak: {args.days:g} days ({spec.samples:,} samples), '
          f'{"one process per node" if args.processes else "one process"}, bag {bag}',
          flush=True)
    t0 = time.perf_counter()
    err = ''
    try:
        tr = run_graph([spec], processes=args.processes, bags=[bag], keep_series=False,
                       progress=tracker, on_started=tracker.started,
                       flush_interval_s=args.flush_interval_s)[0]
    except RuntimeError as exc:       # messages lost, a node died
        err = str(exc)
        tr = None
    wall = time.perf_counter() - t0
    nparts, problems, counts = check_parts(bag, spec.samples)
    n = spec.samples
    per_sample = per_sample_topics(spec.namespace)
    short = {t: n - c for t, c in counts.items() if t in per_sample and c != n}
    print(f'wall time {format_duration(wall)} ({n / wall:,.0f} samples/s)')
    if tr is not None:
        print(f'samples aligned {tr.samples:,} of {n:,}; MAE {tr.metrics["mae"]:.4f} °C, '
              f'RMSE {tr.metrics["rmse"]:.4f} °C')
    print(f'messages lost: {err or "0 (no sequence gap)"}; topics short of {n:,} messages: '
          f'{short or "none"}')
    print(f'parts written {nparts}; unreadable: {problems or "none"}; bag size '
          f'{sum(f.stat().st_size for f in bag.rglob("*") if f.is_file()) / 2**20:,.0f} MiB')
    rows = tracker.rows
    first = next((r for r in rows if r[0] >= 1.0), None)
    if first is not None and rows[-1][0] > first[0]:
        span = rows[-1][0] - first[0]
        for name in rows[-1][2]:
            growth = rows[-1][2][name] - first[2][name]
            print(f'growth after day 1, {name}: {growth:+.1f} MiB over {span:.2f} days '
                  f'({growth / span:+.2f} MiB/day)')
    if tmp is not None and not args.keep:
        shutil.rmtree(tmp, ignore_errors=True)
    return 1 if (err or problems or short) else 0


if __name__ == '__main__':
    sys.exit(main())
