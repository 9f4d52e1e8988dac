"""Stitching the parts' edges: a sample whose topics a wall-clock cut put in two (or, for a
part of one sample time, three) parts is one row of the report, counted once, with the duty
held across the parts."""
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
import pytest

import peltier_chamber.report.summary as summary
from peltier_chamber.report.load import Aligner
from peltier_chamber.report.summary import EDGE_S, Plan, edges, summarise_bag

S = 10**9
EDGE = int(EDGE_S * S)


@dataclass
class FakePart:
    name: str
    start_ns: int
    end_ns: int
    events: list


def part(name, events):
    """A part as rosbags reports it: its span from the first message to 1 ns past the last."""
    times = [t for t, _, _ in events]
    return FakePart(name, min(times), max(times) + 1, sorted(events, key=lambda e: e[0]))


def full(t_s, duty=None):
    ev = [(t_s * S, 'reference', 1.0 * t_s), (t_s * S, 'air_temperature', 1.0 * t_s + 0.5)]
    return ev + ([(t_s * S, 'duty', duty)] if duty is not None else [])


def report_rows(monkeypatch, parts, jobs=1):
    """The report's accumulator over ``parts`` and its incomplete sample times."""
    monkeypatch.setattr(summary, 'read_events', lambda scan, p: iter(p.events))

    scan = SimpleNamespace(parts=parts)
    acc, _, _, _, incomplete = summarise_bag(scan, Plan(0.0, 1.0), jobs=jobs)
    return acc, incomplete


def test_edges_are_what_the_neighbours_can_share():
    p = FakePart('b', 100 * S, 160 * S + 1, [])
    # a neighbour ending at the part's first sample (1 ns past it) shares that time: head; one
    # that starts at its last sample shares that: tail
    assert edges(p, 100 * S + 1, 160 * S) == (100 * S + 1, 160 * S)
    # neighbours that share nothing: no head (before the start), no tail (past the end)
    assert edges(p, 99 * S + 1, 161 * S) == (99 * S + 1, 161 * S)
    # the first and the last part: no neighbour on that side
    assert edges(p, None, None) == (100 * S - 1, 160 * S + 2)
    # a neighbour that overlaps far: at most EDGE_S
    long = FakePart('c', 0, 5000 * S, [])
    assert edges(long, 4000 * S, 1000 * S) == (EDGE, 5000 * S - EDGE)


def one_pass(parts):
    """The oracle: every event of every part aligned in one pass, in time order."""
    rows = []
    al = Aligner(lambda t, v: rows.append(v))
    for t, name, v in sorted((e for p in parts for e in p.events), key=lambda e: e[0]):
        if name != 'electrical_power':
            al.event(t, name, v)
    al.flush()
    v = np.concatenate(rows)
    return v.shape[0], float(np.nansum(np.abs(v[:, 4]))), al.incomplete


@pytest.mark.parametrize('case', ['two-way', 'one-time part', 'two one-time parts',
                                  'split in a short part', 'duty only in the middle'])
def test_a_cut_sample_is_one_row_with_the_duty_held(monkeypatch, case):
    # a long part of full samples 0..1999 (duty 0.25), the case's parts, a part of 300 full
    # samples after them with no duty (the last one holds): the report's rows, their duties and
    # incomplete count equal one pass over all the events
    a = [e for t in range(2000) for e in full(t, 0.25)]
    nxt = 2004
    if case == 'two-way':                     # 2000 cut between a and the next part
        a += [(2000 * S, 'reference', 2000.0)]
        mids = [[(2000 * S, 'air_temperature', 2000.5)] + full(2001) + full(2002) + full(2003)]
    elif case == 'one-time part':             # 2000 in three parts
        a += [(2000 * S, 'reference', 2000.0)]
        mids = [[(2000 * S, 'air_temperature', 2000.5)],
                [(2000 * S, 'duty', 0.5)] + full(2001) + full(2002) + full(2003)]
    elif case == 'two one-time parts':        # 2000 in four parts
        a += [(2000 * S, 'reference', 2000.0)]
        mids = [[(2000 * S, 'air_temperature', 2000.5)], [(2000 * S, 'duty', 0.5)],
                [(2000 * S, 'cell_temperature', 9.0)] + full(2001) + full(2002) + full(2003)]
    elif case == 'split in a short part':     # 2000 and 2001 both cut between a and b
        a += [(2000 * S, 'reference', 2000.0), (2001 * S, 'reference', 2001.0)]
        mids = [[(2000 * S, 'air_temperature', 2000.5), (2000 * S, 'duty', 0.5),
                 (2001 * S, 'air_temperature', 2001.5)] + full(2002) + full(2003)]
    else:                                     # a long part whose middle holds only a duty
        mids = [full(2000, 0.1) + [(2700 * S, 'duty', 0.7), (3300 * S, 'electrical_power', 1.0)]]
        nxt = 3301
    c = [e for t in range(nxt, nxt + 300) for e in full(t)]      # within EDGE_S
    parts = [part('a', a)] + [part(f'm{i}', m) for i, m in enumerate(mids)] + [part('c', c)]
    n, duty_sum, bad = one_pass(parts)
    assert bad == 0
    for jobs in (1, 2):
        acc, incomplete = report_rows(monkeypatch, parts, jobs)
        assert (acc.rows, incomplete) == (n, 0)
        assert acc.track.result()['mae'] == pytest.approx(0.5, abs=1e-12)
        assert acc.abs_duty.value == pytest.approx(duty_sum, abs=1e-9)
