"""What the Foxglove live view costs the lockstep graph (a figure, not a test).

The graph of ``peltier-chamber run`` (four nodes + trial monitor, one process) plays a trial of
``hours`` (default 2 h) as fast as it can, without and with a ``live_view`` node whose server
has one client connected (a separate process, as the Foxglove app would be) subscribed to every
channel. Interleaved pairs (without, with) so both runs of a pair see the same machine load; the
median ratio of wall times is the figure (target <= 1.10); the order of the two runs alternates
from pair to pair. Also printed: the messages the
client received and what decimation kept.

Usage: python bench/bench_live_view.py [hours] [pairs] [max_rate_hz] [alarms]
(``alarms``: also the alarm node's cost, in pairs of its own)
"""
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import replace

os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 100))
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')


def client_main(port: int) -> None:
    """The client process: subscribe everything, count messages until SIGTERM."""
    from websockets.sync.client import connect
    count = {'n': 0, 'bytes': 0}
    stop = {'now': False}
    signal.signal(signal.SIGTERM, lambda *a: stop.update(now=True))
    with connect(f'ws://127.0.0.1:{port}', subprotocols=['foxglove.sdk.v1'], max_size=None,
                 open_timeout=10) as ws:
        subscribed = False
        print('connected', flush=True)
        while not stop['now']:
            try:
                m = ws.recv(timeout=0.1)
            except TimeoutError:
                continue
            if isinstance(m, str):
                d = json.loads(m)
                if d['op'] == 'advertise' and not subscribed:
                    subs = [{'id': i, 'channelId': c['id']}
                            for i, c in enumerate(d['channels'], 1)]
                    ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subs}))
                    subscribed = True
                    print(f'subscribed {len(subs)}', flush=True)
            else:
                count['n'] += 1
                count['bytes'] += len(m)
    print(json.dumps(count), flush=True)


def _cpu_s() -> float:
    """CPU time of this process, every thread (the graph's and the server's)."""
    import resource
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def run_once(prof: str, with_view: bool, rate_hz: float, with_alarms: bool = False):
    import rclpy
    from rclpy.parameter import Parameter
    from peltier_chamber.nodes.bringup import ChamberSpec, InProcessChamber
    from peltier_chamber.nodes.common import make_executor, spin_once
    from peltier_chamber.nodes.monitor import TrialMonitor
    spec = ChamberSpec(profile=prof, log_level='warn').resolved()
    spec = replace(spec, extra={'plant_sim': {'autostart': False}})
    ctx = rclpy.Context()
    rclpy.init(context=ctx, args=['--ros-args', '--log-level', 'warn'])
    nodes, client, chamber, lv = [], None, None, None
    try:
        ex = make_executor(ctx)
        mon = TrialMonitor(namespace=spec.namespace, context=ctx)
        nodes.append(mon)
        chamber = InProcessChamber(spec, ctx)
        nodes += chamber.nodes
        if with_alarms:
            from peltier_chamber.nodes.alarm_node import AlarmNode
            nodes.append(AlarmNode(namespace=spec.namespace, context=ctx))
        if with_view:
            from peltier_chamber.nodes.live_view import LiveView
            lv = LiveView(namespace=spec.namespace, context=ctx, parameter_overrides=[
                Parameter('port', value=0), Parameter('max_rate_hz', value=rate_hz),
                Parameter('duration_s', value=float(spec.duration_s))])
            nodes.append(lv)
            client = subprocess.Popen([sys.executable, __file__, '--client', str(lv.port)],
                                      stdout=subprocess.PIPE, text=True)
        for n in nodes:
            ex.add_node(n)
        deadline = time.monotonic() + 30
        while (not mon.matched() or (lv is not None and len(lv.subscribed_topics) < len(lv._served))
               or not all(getattr(n, 'matched', lambda: True)() for n in nodes)):
            spin_once(ex, 0.05, ctx.ok)
            if time.monotonic() > deadline:
                raise TimeoutError('graph or client not ready')
        mon.start_trial()
        t0, c0 = time.perf_counter(), _cpu_s()
        while not (mon.complete and mon.count() >= spec.samples):
            spin_once(ex, 0.05, ctx.ok)
        wall, cpu = time.perf_counter() - t0, _cpu_s() - c0
        got = None
        if client is not None:
            for _ in range(5):
                spin_once(ex, 0.05, ctx.ok)
            client.send_signal(signal.SIGTERM)
            out, _ = client.communicate(timeout=10)
            got = json.loads(out.strip().splitlines()[-1])
        return (wall, cpu), spec.samples, got
    finally:
        if client is not None and client.poll() is None:
            client.kill()
            client.wait()
        for n in nodes:
            if n is not None and (chamber is None or n not in chamber.nodes):
                n.destroy_node()
        if chamber is not None:
            chamber.destroy()
        rclpy.try_shutdown(context=ctx)


def _alarm_pairs(prof: str, pairs: int) -> None:
    """The alarm node's cost on the same graph (it reads every sample, through a tap)."""
    walls, cpus = [], []
    for i in range(pairs):
        order = (False, True) if i % 2 == 0 else (True, False)
        res = {a: run_once(prof, False, 10.0, with_alarms=a)[0] for a in order}
        walls.append(res[True][0] / res[False][0])
        cpus.append(res[True][1] / res[False][1])
    walls.sort()
    cpus.sort()
    print(f'lockstep graph + alarm node, {pairs} interleaved pairs: wall time median '
          f'{walls[pairs // 2]:.3f} x without (pairs {", ".join(f"{100 * (q - 1):.1f}" for q in walls)} %), '
          f'CPU time median {cpus[pairs // 2]:.3f} x (pairs '
          f'{", ".join(f"{100 * (q - 1):.1f}" for q in cpus)} %)')


def main() -> None:
    hours = float(sys.argv[1]) if len(sys.argv) > 1 else 2.0
    pairs = int(sys.argv[2]) if len(sys.argv) > 2 else 5
    rate = float(sys.argv[3]) if len(sys.argv) > 3 else 10.0
    with tempfile.TemporaryDirectory() as d:
        prof = os.path.join(d, 'p.csv')
        with open(prof, 'w') as f:
            f.write('time_s,temperature_c\n')
            for k in range(int(hours * 4) + 1):
                f.write(f'{k * 900},{4.0 + 3.0 * (k % 3 == 0)}\n')
        ratios, cpu_ratios, received = [], [], []
        for i in range(pairs):
            # the order alternates within the pairs (on a loaded machine one position of the
            # pair is systematically faster), so order effects cancel in the median
            if i % 2 == 0:
                (plain, pcpu), n, _ = run_once(prof, False, rate)
                (view, vcpu), _, got = run_once(prof, True, rate)
            else:
                (view, vcpu), _, got = run_once(prof, True, rate)
                (plain, pcpu), n, _ = run_once(prof, False, rate)
            ratios.append(view / plain)
            cpu_ratios.append(vcpu / pcpu)
            received.append((got, view))
            print(f'  pair: without {plain:.2f} s ({n / plain:,.0f} steps/s, CPU {pcpu:.2f} s), '
                  f'with the view {view:.2f} s (CPU {vcpu:.2f} s): wall ratio {view / plain:.3f}'
                  f', CPU ratio {vcpu / pcpu:.3f}; client got {got["n"]} messages, '
                  f'{got["bytes"] / 1024:.0f} KiB', flush=True)
        if len(sys.argv) > 4 and sys.argv[4] == 'alarms':
            _alarm_pairs(prof, pairs)
        ratios.sort()
        cpu_ratios.sort()
        med = ratios[len(ratios) // 2]
        cmed = cpu_ratios[len(cpu_ratios) // 2]
        msgs = sorted(g['n'] / w for g, w in received)[len(received) // 2]
        print(f'lockstep graph ({n} samples) + live view with one client on every channel '
              f'(max_rate_hz {rate:g}), {pairs} interleaved pairs: wall time median {med:.3f} x '
              f'without (overhead {100 * (med - 1):.1f} %; pairs '
              f'{", ".join(f"{100 * (q - 1):.1f}" for q in ratios)} %); CPU time of the graph '
              f'process median {cmed:.3f} x (pairs '
              f'{", ".join(f"{100 * (q - 1):.1f}" for q in cpu_ratios)} %); the client received '
              f'{msgs:,.0f} messages/s (target overhead <= 10 %)')

if __name__ == '__main__':
    if len(sys.argv) > 2 and sys.argv[1] == '--client':
        client_main(int(sys.argv[2]))
    else:
        main()
