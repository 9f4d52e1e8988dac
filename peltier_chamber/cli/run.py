"""``peltier-chamber run``: the main job: the ROS graph plays a profile to its end."""
from __future__ import annotations

import sys
from pathlib import Path

from .common import METRIC_LABELS, write_json

NAME = 'run'
HELP = ('the main job: the ROS graph plays a profile to its end')


def add_arguments(p) -> None:
    from ..nodes.bringup import add_chamber_arguments
    from ..core.trial_spec import SIM_PLANTS
    add_chamber_arguments(p, log_level='warn', plants=SIM_PLANTS)
    p.add_argument('--bag', help='bag directory (default out/bags/trial-<date>-<time>)')
    p.add_argument('--storage', default='mcap', choices=['mcap', 'sqlite3'])
    p.add_argument('--no-bag', action='store_true', help='do not record')
    p.add_argument('--flush-interval-s', type=float, default=60.0,
                   help='wall time between bag parts: the most a hard kill can lose')
    p.add_argument('--json', action='store_true', help='print the metrics as JSON')
    p.add_argument('--metrics-json', help='also write the metrics JSON to this file')


def _bag_dirs(args, specs) -> list:
    if args.no_bag:
        return []
    import time as _time
    from ..nodes.bringup import bag_dirs
    return bag_dirs(args.bag or Path('out') / 'bags' / _time.strftime('trial-%Y%m%d-%H%M%S'),
                    specs)


def _write_trial_json(bag: Path, spec, args) -> None:
    from dataclasses import replace
    from ..nodes.bringup import write_trial_json
    write_trial_json(bag, replace(spec, storage=args.storage),
                     'peltier-chamber ' + ' '.join(sys.argv[1:]), processes=bool(args.processes))


def run(args) -> int:
    from ..nodes.bringup import specs_from_args
    from ..nodes.trial import run_graph
    from ..recording.bag import check_writable
    specs = specs_from_args(args)
    bags = _bag_dirs(args, specs)
    for bag, spec in zip(bags, specs):
        check_writable(bag)            # refused before anything starts
        _write_trial_json(bag, spec, args)
    try:
        trials = run_graph(specs, processes=args.processes, bags=bags, storage=args.storage,
                           flush_interval_s=args.flush_interval_s,
                           progress=not args.json and sys.stderr.isatty())
    except KeyboardInterrupt:
        print('run: interrupted, every node stopped', file=sys.stderr)
        return 130
    for tr in trials:
        if args.json:
            continue
        s = tr.spec
        print(f'run: {s.namespace}: profile {s.profile} ({s.duration_s / 3600:.1f} h), controller '
              f'{s.controller_set}, plant {s.plant}, ambient {s.ambient_c} °C, seed {s.seed}'
              f'{", one process per node" if args.processes else ""}')
        print(f'  {tr.samples} samples in {tr.wall_s:.2f} s ({tr.steps_per_s:,.0f} steps/s, '
              f'{s.duration_s / tr.wall_s:,.0f}x real time)')
        for key, label, unit in METRIC_LABELS:
            print(f'  {label:6s} {tr.metrics[key]:10.4f} {unit}')
    for bag in bags:
        print(f'  bag: {bag}', file=sys.stderr if args.json else sys.stdout)
    metrics = trials[0].metrics if len(trials) == 1 else {
        tr.spec.namespace: tr.metrics for tr in trials}
    if args.json:
        write_json(metrics, '-')
    if args.metrics_json:
        write_json(metrics, args.metrics_json)
    return 0
