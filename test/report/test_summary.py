"""Stitching the parts' edges: a sample whose topics a wall-clock cut put in two (or, for a
part of one sample time, three) parts is one row of the report, counted once."""
import math

from peltier_chamber.report.load import FLAGS, PartInfo
from peltier_chamber.report.summary import (EDGE_S, PartResult, Plan, TrialAccumulator, _Neumaier,
                                            edge_window_ns, stitch)

S = 10**9


def part(plan, head=(), tail=()):
    return PartResult(TrialAccumulator(plan), list(head), list(tail), math.nan, _Neumaier(), 0,
                      dict.fromkeys(FLAGS, False), 0)


def test_the_edge_is_half_a_short_part():
    def info(start_s, end_s):
        return PartInfo.__new__(PartInfo), start_s * S, end_s * S

    for (start, end), want in (((0, 3000), EDGE_S * S), ((0, 60), 30 * S), ((5, 5), 0)):
        p, p.start_ns, p.end_ns = info(start, end)
        assert edge_window_ns(p) == want


def test_a_sample_cut_across_three_parts_is_one_row():
    plan = Plan(0.0, 1.0)
    a = part(plan, tail=[(9 * S, 'reference', 1.0), (9 * S, 'air_temperature', 1.5),
                         (10 * S, 'reference', 2.0), (10 * S, 'duty', 0.25)])
    b = part(plan, head=[(10 * S, 'air_temperature', 2.5)])            # one sample time
    c = part(plan, head=[(10 * S, 'cell_temperature', 3.0), (11 * S, 'reference', 4.0),
                         (11 * S, 'air_temperature', 4.5)])
    total, _, _, _, incomplete = stitch([a, b, c], plan)
    assert total.rows == 3 and incomplete == 0
    assert total.track.result()['mae'] == (0.5 + 0.5 + 0.5) / 3
    assert total.present.tolist() == [3, 3, 1, 0, 2]        # face once, duty held from t = 10 s
