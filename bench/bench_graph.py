"""Lockstep graph speed against the rclpy ceiling, measured in the same run (a figure, not a test).

1. Ceiling: raw rclpy request/response between two nodes in one process (a Float64 ping-pong,
   reliable QoS), with the single-threaded executor and with the EventsExecutor the graph uses.
2. The lockstep graph of ``peltier-chamber run`` (four nodes + monitor, one process) on a trial of
   ``hours`` (default 2 h; 24 for the full trial), steps/s and the ratio to both ceilings.
3. The recorder's overhead: the graph without and with a bag, in interleaved pairs, median.
4. The same graph with one OS process per node (short trial).

Usage: python bench/bench_graph.py [hours]
"""
import os
import sys
import tempfile
import time

os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 100))
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402

from peltier_chamber.nodes.bringup import ChamberSpec  # noqa: E402
from peltier_chamber.nodes.common import make_executor  # noqa: E402
from peltier_chamber.nodes.common import DATA_QOS  # noqa: E402
from peltier_chamber.nodes.trial import run_graph  # noqa: E402


PAIRS = 5


def ping_pong(executor_factory, n=4000) -> float:
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    a = rclpy.create_node('ping', context=ctx)
    b = rclpy.create_node('pong', context=ctx)
    ex = executor_factory(ctx)
    ex.add_node(a)
    ex.add_node(b)
    pub_b = b.create_publisher(Float64, 'pong', DATA_QOS)
    b.create_subscription(Float64, 'ping', lambda m: pub_b.publish(m), DATA_QOS)
    pub_a = a.create_publisher(Float64, 'ping', DATA_QOS)
    count = [0]

    def on_pong(m):
        count[0] += 1
        if count[0] < n:
            pub_a.publish(Float64(data=float(count[0])))
    a.create_subscription(Float64, 'pong', on_pong, DATA_QOS)
    while pub_a.get_subscription_count() < 1 or pub_b.get_subscription_count() < 1:
        ex.spin_once(timeout_sec=0.01)
    t0 = time.perf_counter()
    pub_a.publish(Float64(data=0.0))
    while count[0] < n:
        ex.spin_once(timeout_sec=0.1)
    rate = n / (time.perf_counter() - t0)
    a.destroy_node()
    b.destroy_node()
    rclpy.try_shutdown(context=ctx)
    return rate


def main():
    hours = float(sys.argv[1]) if len(sys.argv) > 1 else 2.0
    st = ping_pong(lambda ctx: SingleThreadedExecutor(context=ctx))
    ev = ping_pong(make_executor)
    print(f'ceiling, request/response between two nodes: {st:,.0f} round trips/s '
          f'(single-threaded executor), {ev:,.0f} round trips/s (EventsExecutor)')
    with tempfile.TemporaryDirectory() as d:
        prof = os.path.join(d, 'p.csv')
        with open(prof, 'w') as f:
            f.write('time_s,temperature_c\n')
            for k in range(int(hours * 4) + 1):
                f.write(f'{k * 900},{4.0 + 3.0 * (k % 3 == 0)}\n')
        tr = run_graph([ChamberSpec(profile=prof)])[0]
        r = tr.steps_per_s
        print(f'lockstep graph, one process: {tr.samples} samples in {tr.wall_s:.1f} s = '
              f'{r:,.0f} steps/s = {r / st:.2f} x the single-threaded ceiling, {r / ev:.2f} x '
              f'the EventsExecutor ceiling; a 24-h trial at this rate: {86401 / r:.0f} s')
        # recorder overhead: interleaved pairs (without, with) so that both runs of a pair see
        # the same machine load; the median pair is the figure
        for storage in ('mcap', 'sqlite3'):
            ratios = []
            for rep in range(PAIRS):
                plain = run_graph([ChamberSpec(profile=prof, log_level='warn')])[0]
                bag = os.path.join(d, f'bag-{storage}-{rep}')
                tb = run_graph([ChamberSpec(profile=prof, log_level='warn')], bags=[bag],
                               storage=storage)[0]
                ratios.append(tb.steps_per_s / plain.steps_per_s)
            size = sum(os.path.getsize(os.path.join(r, f)) for r, _, fs in os.walk(bag)
                       for f in fs)
            ratios.sort()
            med = ratios[len(ratios) // 2]
            print(f'lockstep graph + recorder ({storage}), {PAIRS} interleaved pairs: '
                  f'{med:.2f} x without recording (overhead {100 * (1 - med):.0f} %, pairs '
                  f'{", ".join(f"{100 * (1 - q):.0f}" for q in ratios)} %); bag '
                  f'{size / 2**20:.1f} MiB = {size / 2**20 * 24 / hours:.0f} MiB per simulated day')
        short = os.path.join(d, 's.csv')
        with open(short, 'w') as f:
            f.write('time_s,temperature_c\n0,6\n1200,6\n')
        tp = run_graph([ChamberSpec(profile=short)], processes=True)[0]
        print(f'lockstep graph, one process per node: {tp.steps_per_s:,.0f} steps/s '
              f'({tp.steps_per_s / st:.2f} x the single-threaded ceiling)')


if __name__ == '__main__':
    main()
