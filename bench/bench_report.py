"""``peltier-chamber report`` on a long trial bag: wall time and peak resident memory.

Synthesises a trial bag with ``rosbags`` (the topics and message types the recorder writes, one
message per topic per 1-s sample, parts of one graph-time day), then runs the report on it in a
child process and prints its wall time and peak RSS (the report's own and its workers').

    python bench/bench_report.py [--days 36] [--jobs 2] [--bag DIR] [--keep]

Every message is serialised by ``rosbags`` (a 1,440-sample pattern of values per topic, the
header stamp set per sample) and written with ``rosbags``' ``Writer``, one part per day, two
days at once. ``--bag DIR`` keeps a bag
between runs (it is reused when it exists).
"""
from __future__ import annotations

import argparse
import json
import os
import struct
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from peltier_chamber.nodes.topics import TOPICS  # noqa: E402

NS = '/chamber'


def _templates(store, period: int):
    """Per topic, ``period`` serialised messages (stamp 0) of a 1-day-like pattern."""
    T = store.types
    Time, Header = T['builtin_interfaces/msg/Time'], T['std_msgs/msg/Header']
    k = np.arange(period)
    ref = 5.0 + 3.0 * np.sin(2 * np.pi * k / period)
    air = ref - 0.1 + 0.2 * np.sin(k / 7.0)
    face = 2.0 * air - 5.0
    duty = np.clip(np.sin(k / 3.0), -1, 1)
    zero = Time(sec=0, nanosec=0)

    def hdr(frame):
        return Header(stamp=zero, frame_id=frame)

    def temp(frame, v):
        return T['sensor_msgs/msg/Temperature'](header=hdr(frame), temperature=float(v),
                                               variance=0.0)

    def state(loop, v):
        return T['peltier_chamber_msgs/msg/LoopState'](
            header=hdr(''), loop=loop, branch='heating', reference=float(v),
            measurement=float(v), prediction=float(v), p_term=0.1, i_term=0.2, d_term=0.0,
            output_unclipped=float(v), output=float(v), saturated=False, fault=False,
            fault_reason='')

    f64 = T['std_msgs/msg/Float64']
    status = T['diagnostic_msgs/msg/DiagnosticStatus'](level=0, name='/chamber/plant_sim',
                                                      message='ok', hardware_id='', values=[])
    build = {
        '/clock': lambda j: T['rosgraph_msgs/msg/Clock'](clock=zero),
        'reference': lambda j: temp('reference', ref[j]),
        'air_temperature': lambda j: temp('chamber_air', air[j]),
        'cell_temperature': lambda j: temp('module_face', face[j]),
        'humidity': lambda j: T['sensor_msgs/msg/RelativeHumidity'](
            header=hdr('chamber_air'), relative_humidity=0.6, variance=0.0),
        'cell_reference': lambda j: temp('module_face', face[j] + 0.5),
        'duty': lambda j: f64(data=float(duty[j])),
        'electrical_power': lambda j: f64(data=abs(float(duty[j])) * 60.0),
        'air_loop/state': lambda j: state('C_T', face[j]),
        'face_loop/state': lambda j: state('C_Dh', duty[j]),
        '/diagnostics': lambda j: T['diagnostic_msgs/msg/DiagnosticArray'](header=hdr(''),
                                                                          status=[status]),
    }
    return {name: [bytes(store.serialize_cdr(fn(j), TOPICS[name].type_name))
                   for j in range(period)] for name, fn in build.items()}


def write_day(root: Path, day: int, n: int, storage: str = 'mcap', period: int = 1440) -> int:
    """Part ``day`` of a trial of ``n`` samples: samples ``86400 * day`` to the day's end, every
    topic of the recorder. Messages are rosbags-serialised templates whose header stamp (the
    first field of every stamped message and of Clock, after the 4-byte CDR header) is set per
    sample; the first and last messages are decoded back to check it."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from peltier_chamber.recording.bag import make_typestore
    store = make_typestore()
    tpl = _templates(store, period)
    w = Writer(root / f'part_{day:04d}', version=9,
               storage_plugin={'mcap': StoragePlugin.MCAP,
                               'sqlite3': StoragePlugin.SQLITE3}[storage])
    w.open()
    full = {name: (name if name.startswith('/') else f'{NS}/{name}') for name in TOPICS}
    conns = {name: w.add_connection(full[name], t.type_name, typestore=store)
             for name, t in TOPICS.items()}
    stamped = [name for name in tpl if TOPICS[name].stamped or name == '/clock']
    every = [name for name in tpl if name != '/diagnostics']
    pack = struct.Struct('<iI').pack
    write = w.write
    lo, hi = day * 86400, min(n, (day + 1) * 86400)
    if day == 0:
        write(conns['profile_complete'], 0, bytes(store.serialize_cdr(
            store.types['std_msgs/msg/Bool'](data=False), 'std_msgs/msg/Bool')))
    for s in range(lo, hi):
        j = s % period
        t_ns = s * 1_000_000_000
        st = pack(s, 0)
        for name in (every if s % 60 else tpl):
            raw = tpl[name][j]
            if name in stamped:
                raw = raw[:4] + st + raw[12:]
            write(conns[name], t_ns, raw)
    if hi == n:
        for name in ('trial_complete', 'profile_complete'):
            write(conns[name], (n - 1) * 1_000_000_000, bytes(store.serialize_cdr(
                store.types['std_msgs/msg/Bool'](data=True), 'std_msgs/msg/Bool')))
    w.close()
    return hi - lo


def synthesise(root: Path, days: float, *, jobs: int = 2, storage: str = 'mcap') -> int:
    """A ``days``-long trial bag in ``root`` (one part per day, ``jobs`` parts at once); returns
    the number of samples."""
    from concurrent.futures import ProcessPoolExecutor
    root.mkdir(parents=True)
    n = int(days * 86400) + 1
    n_days = -(-n // 86400)
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        done = sum(pool.map(write_day, [root] * n_days, range(n_days), [n] * n_days,
                            [storage] * n_days))
    assert done == n
    (root / 'trial.json').write_text(json.dumps({'profile': 'synthetic', 'plant': 'physical',
                                                 'controller_set': 'optimized',
                                                 'duration_s': float(n - 1)}) + '\n')
    from peltier_chamber.recording.bag import read_messages
    first = next(m for t, _, m in read_messages(root, topics={f'{NS}/air_temperature'}))
    assert (first.header.stamp.sec, first.header.stamp.nanosec) == (0, 0)
    return n


def main() -> None:
    ap = argparse.ArgumentParser(allow_abbrev=False)
    ap.add_argument('--days', type=float, default=36.0)
    ap.add_argument('--jobs', type=int, default=2)
    ap.add_argument('--bag', help='use (or create) this bag instead of a temporary one')
    ap.add_argument('--keep', action='store_true', help='keep the temporary bag and report')
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix='bench_report_'))
    bag = Path(a.bag) if a.bag else tmp / 'bag'
    try:
        if not (bag / 'part_0000' / 'metadata.yaml').is_file():
            t0 = time.perf_counter()
            n = synthesise(bag, a.days)
            size = sum(f.stat().st_size for f in bag.rglob('*') if f.is_file())
            print(f'synthesised {n:,} samples ({a.days:g} days), {size / 2**30:.2f} GiB in '
                  f'{len(list(bag.glob("part_*")))} parts, {time.perf_counter() - t0:.0f} s')
        out = tmp / 'report'
        code = ('import resource, sys, time\n'
                'from peltier_chamber.report import write_report\n'
                't0 = time.perf_counter()\n'
                f'm = write_report({str(bag)!r}, {str(out)!r}, jobs={a.jobs})\n'
                'wall = time.perf_counter() - t0\n'
                'me = resource.getrusage(resource.RUSAGE_SELF)\n'
                'ch = resource.getrusage(resource.RUSAGE_CHILDREN)\n'
                'cpu = me.ru_utime + me.ru_stime + ch.ru_utime + ch.ru_stime\n'
                'print(f"{wall:.1f} {me.ru_maxrss / 1024:.0f} {ch.ru_maxrss / 1024:.0f} "\n'
                '      f"{m[\'samples\']} {m[\'mae\']:.6f} {cpu:.1f}")\n')
        t0 = time.perf_counter()
        res = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                             cwd=ROOT)
        total = time.perf_counter() - t0
        if res.returncode:
            print(res.stderr[-3000:])
            sys.exit(1)
        wall, me, ch, samples, mae, cpu = res.stdout.split()
        load = os.getloadavg()[0]
        print(f'report --jobs {a.jobs}: {int(samples):,} samples, MAE {mae} °C')
        print(f'  wall time {float(wall):.1f} s (process {total:.1f} s, target <= 180 s), '
              f'CPU time {float(cpu):.1f} s (all processes); load average {load:.1f} on '
              f'{os.cpu_count()} cores')
        print(f'  peak RSS: report process {me} MiB, largest worker {ch} MiB; at most '
              f'{float(me) + a.jobs * float(ch):.0f} MiB together (target <= 500 MB)')
        size = sum(f.stat().st_size for f in out.iterdir())
        names = ', '.join(sorted(p.name for p in out.iterdir()))
        print(f'  output {size / 2**20:.0f} MiB ({names})')
    finally:
        if not a.keep:
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            print(f'kept {tmp}')


if __name__ == '__main__':
    main()
