"""``peltier-chamber run``: the main job: the ROS graph plays a profile to its end.

The header is printed when the run starts; progress goes to stderr (a live line on a terminal,
a line per 10 % otherwise); the metrics come from the constant-memory monitor
(``docs/unattended.md``). ``--resume DIR`` continues an interrupted simulated trial in its
folder (:mod:`peltier_chamber.nodes.resume`).
"""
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
    p.add_argument('--domain-id', type=int, metavar='N',
                   help='run on ROS domain N (default: a free domain of its own, so a '
                   'rehearsal never disturbs a chamber on the lab\'s domain)')
    p.add_argument('--resume', metavar='TRIAL_DIR',
                   help='continue an interrupted simulated trial from its trial.json and its '
                   'last complete bag part (new parts appended in the same folder)')


def _bag_dirs(args, specs) -> list:
    if args.no_bag:
        return []
    import time as _time
    from ..nodes.bringup import bag_dirs
    return bag_dirs(args.bag or Path('out') / 'bags' / _time.strftime('trial-%Y%m%d-%H%M%S'),
                    specs)


def _command() -> str:
    return 'peltier-chamber ' + ' '.join(sys.argv[1:])


def _write_trial_json(bag: Path, spec, args) -> None:
    from dataclasses import replace
    from ..nodes.bringup import write_trial_json
    from ..nodes.resume import record_start
    # the graph's recorder and alarm node come with every recorded run (run_graph): the file
    # says so, as chamber_bringup's does (a resume by run starts them itself again)
    write_trial_json(bag, replace(spec, storage=args.storage, bag=str(bag), alarms=True),
                     _command(), processes=bool(args.processes))
    record_start(bag, _command())


def alarm_summary(bag) -> str:
    """One line on the trial's alarms (``alarms.jsonl``, a resume's earlier ones too): how many
    were raised, which are still active at the end."""
    from ..core.alarms import open_alarms, read_alarms
    from ..core.errors import PeltierChamberError
    try:
        events = read_alarms(Path(bag) / 'alarms.jsonl')
    except (OSError, PeltierChamberError) as exc:     # the trial is done: say it, go on
        return f'alarms: {Path(bag) / "alarms.jsonl"} cannot be read ({exc})'
    raised = sum(e.action == 'raise' for e in events)
    active = sorted(e.alarm_id for e in open_alarms(events))
    return (f'alarms: {raised} raised, ' + (f'{len(active)} active at the end: '
            f'{", ".join(active)}' if active else 'none active at the end')
            + f' ({Path(bag) / "alarms.jsonl"})')


def header(spec, processes: bool = False, plan=None) -> str:
    s = spec
    line = (f'run: {s.namespace}: profile {s.profile} ({s.duration_s / 3600:.1f} h), controller '
            f'{s.controller_set}, plant {s.plant}, ambient {s.ambient_c} °C, seed {s.seed}'
            f'{", one process per node" if processes else ""}')
    if plan is not None:
        where = ('pre-conditioning again: the profile had not started'
                 if plan.preconditioning else
                 f'profile time {plan.profile_time_s / 3600:.2f} h')
        line += (f'\n  resuming at sample {plan.first_sample} (t = {plan.t_s / 3600:.2f} h, '
                 f'{where}) from '
                 f'{plan.complete_parts[-1]}; new parts from part_{plan.next_part:04d}'
                 + (f'; unclosed part left as it is: {", ".join(plan.unclosed_parts)}'
                    if plan.unclosed_parts else ''))
    return line


def _resume_plan(args):
    """The plan of ``--resume`` (refused with a one-line reason, nothing changed)."""
    from ..core.errors import ConfigError
    from ..core.trial_spec import (DEFAULT, kept_options_given, preview_flags_given,
                                   spec_from_args)
    from ..nodes.bringup import refuse_plan_file_with_resume
    from ..nodes.resume import plan_resume
    for flag, bad in (('--bag', args.bag), ('--no-bag', args.no_bag),
                      ('--namespace', args.namespace and len(args.namespace) > 1)):
        if bad:
            raise ConfigError(f'--resume {args.resume}: {flag} cannot be used with a resume '
                              '(the trial folder is the bag; one chamber)')
    refuse_plan_file_with_resume(args)
    # options given on the command line (not their defaults) must match the trial
    asked = spec_from_args(args)            # a value other than the default was given
    given = {**kept_options_given(
        asked, lambda field, _: getattr(asked, field) != getattr(DEFAULT, field)),
        **preview_flags_given(args)}
    plan = plan_resume(
        args.resume,
        profile=args.profile or None,
        controller_set=args.controller if args.controller != DEFAULT.controller_set else None,
        plant=args.plant if args.plant != DEFAULT.plant else None, given=given)
    if plan.hardware:
        raise ConfigError(f'--resume {args.resume}: a hardware trial: resume it with '
                          f'chamber_bringup --resume {args.resume} (run drives a simulated '
                          'chamber; docs/resume.md)')
    return plan


def _domain_in_use(domain: int, wait_s: float = 0.5) -> bool:
    """Whether another ROS node is on ``domain`` (localhost discovery), watched for ``wait_s``."""
    import os
    import time
    import rclpy
    from ..nodes.common import shut_down
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    try:
        node = rclpy.create_node(f'run_probe_{os.getpid()}', context=ctx,
                                 start_parameter_services=False, enable_rosout=False)
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline:
            if len(node.get_node_names()) > 1:
                return True
            time.sleep(0.05)
        return False
    finally:
        shut_down(ctx)


def isolate(domain_id: int | None) -> int:
    """The ROS domain of this run, set in the environment before any rclpy context exists (the
    nodes of --processes inherit it): ``domain_id`` if given (refused while another chamber is
    there), else the first free domain counted from this process's id: of 215-232 first (their
    DDS ports lie outside Linux's ephemeral range, 32768-60999, as do those of 0-101, the
    lab's own), then of 150-214."""
    import os
    from ..core.errors import ConfigError
    if domain_id is not None:
        if not 0 <= domain_id <= 232:
            raise ConfigError(f'--domain-id {domain_id}: a ROS domain is 0-232')
        if _domain_in_use(domain_id, 2.0):     # asked for once: watch long enough to be sure
            raise ConfigError(f'--domain-id {domain_id}: other ROS nodes run on that domain; a '
                              'rehearsal there could disturb them: leave --domain-id out')
        chosen = domain_id
    else:
        k = os.getpid()
        for band in (range(215, 233), range(150, 215)):
            order = [band[(k + i) % len(band)] for i in range(len(band))]
            chosen = next((d for d in order if not _domain_in_use(d, 0.2)), None)
            if chosen is not None:
                break
        else:
            raise ConfigError('run: no free ROS domain in 150-232 for an isolated run')
    os.environ['ROS_DOMAIN_ID'] = str(chosen)
    return chosen


def run(args) -> int:
    from dataclasses import replace
    from ..nodes.bringup import specs_from_args, warn_duration
    from ..nodes.trial import run_graph
    from ..recording.bag import check_writable, space_warning, space_warnings
    from ..core.errors import ConfigError
    if not 1.0 <= args.flush_interval_s <= 3600.0:
        raise ConfigError(f'--flush-interval-s {args.flush_interval_s:g}: the wall time between '
                          'bag parts must be 1-3600 s')
    domain = isolate(args.domain_id)
    plan = None
    if args.resume:
        plan = _resume_plan(args)
        # run_graph records into the folder and runs the alarm node itself (bag, alarms of
        # the trial.json are what it did): the chamber gets neither a second time
        specs = [replace(plan.spec, bag='', alarms=False, log_level=args.log_level,
                         real_time_factor=args.real_time_factor)]
        bags = [Path(args.resume)]
        storage = plan.spec.storage
        warning = space_warning(bags[0], plan.samples_left, storage)
        if warning:
            print(f'peltier-chamber run: warning: {warning}', file=sys.stderr, flush=True)
    else:
        specs = specs_from_args(args)
        warn_duration(specs, 'peltier-chamber run')
        bags = _bag_dirs(args, specs)
        storage = args.storage
        for bag in bags:
            check_writable(bag)            # refused before anything starts
        # told now, and alarmed by the recorder in time; chambers on one disk count together
        for warning in space_warnings([(b, s.samples, storage) for b, s in zip(bags, specs)]):
            print(f'peltier-chamber run: warning: {warning}', file=sys.stderr, flush=True)
        for bag, spec in zip(bags, specs):
            _write_trial_json(bag, spec, args)
    out = sys.stderr if args.json else sys.stdout
    for s in specs:
        print(header(s, args.processes, plan), file=out, flush=True)
    print(f'  on ROS domain {domain}' + ('' if args.domain_id is not None else
          ' (a free domain of its own: --domain-id N to run where other tools can watch)'),
          file=out, flush=True)
    if plan is not None:
        plan.record(_command())
    import signal
    from ..nodes.common import on_stop_signal
    # SIGTERM (kill, timeout, systemd) as Ctrl-C: every node stops, the open part is closed
    old_term = signal.signal(signal.SIGTERM, on_stop_signal)
    try:
        trials = run_graph(specs, processes=args.processes, bags=bags, storage=storage,
                           flush_interval_s=args.flush_interval_s, keep_series=False,
                           resume=[plan] if plan else None,
                           progress='tty' if sys.stderr.isatty() else 'lines')
    except KeyboardInterrupt as exc:
        where = ''
        done, total, dt_s = getattr(exc, 'trial_position', None) or (0, 1, 1.0)
        if done is None:
            where = ' while pre-conditioning (the profile had not started)'
        elif done > 0:
            from ..nodes.trial import format_duration
            where = (f' at t = {format_duration((done - 1) * dt_s)} '
                     f'({100.0 * done / max(total, 1):.1f} % of the trial'
                     + (f', chamber {specs[0].namespace}' if len(specs) > 1 else '') + ')')
        print(f'run: interrupted{where}, every node stopped' + (
            f'; continue it with: peltier-chamber run --resume {bags[0]}' if bags else ''),
            file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, old_term)
    for tr in trials:
        if args.json:
            continue
        s = tr.spec
        print(f'run: {s.namespace}: {tr.samples} samples in {tr.wall_s:.2f} s '
              f'({tr.steps_per_s:,.0f} steps/s, {tr.samples * s.dt_s / tr.wall_s:,.0f}x real '
              'time)' + (f'; metrics over the whole trial ({tr.metrics["samples"]} samples)'
                         if plan else '')
              + ((f'; {tr.metrics["precondition"]["samples"]} pre-conditioning samples '
                  f'over the whole trial' if plan else
                  f'; the first {tr.metrics["precondition"]["samples"]} pre-conditioning')
                 + f' ({tr.metrics["precondition"]["duration_s"] / 3600:.2f} h), not in the '
                 'metrics' if tr.metrics.get('precondition') else ''))
        for key, label, unit in METRIC_LABELS:
            print(f'  {label:6s} {tr.metrics[key]:10.4f} {unit}')
    for bag in bags:
        print(f'  bag: {bag}', file=out)
        print(f'  {alarm_summary(bag)}', file=out)
    metrics = trials[0].metrics if len(trials) == 1 else {
        tr.spec.namespace: tr.metrics for tr in trials}
    if args.json:
        write_json(metrics, '-')
    if args.metrics_json:
        write_json(metrics, args.metrics_json)
    return 0
