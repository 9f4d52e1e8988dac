"""The gap of a resumed (hardware) trial in the report: a line with its start, end and length,
its samples counted apart from the missing ones, and kept out of every metric (the
time-integral indices too: the gap's length is taken out of their time axis)."""
import json

import numpy as np
import pytest

from peltier_chamber.core.metrics import INDEX_KEYS, TRACKING_KEYS, performance_indices, \
    trial_metrics
from peltier_chamber.report import write_report
from peltier_chamber.report.summary import Plan
from test.recording.test_report import Trial

GAP = range(6000, 6060)          # 60 samples never recorded: the host was down


def test_a_gap_is_a_line_of_the_report_and_out_of_the_metrics(tmp_path):
    tr = Trial()
    skip = {name: GAP for name in ('reference', 'air_temperature', 'cell_temperature',
                                   'cell_reference', 'duty')}
    bag = tmp_path / 'bag'
    tr.write(bag, flush_every=13, skip=skip)
    info = json.loads((bag / 'trial.json').read_text())
    gap = {'start_s': 5999.0, 'end_s': 6060.0, 'length_s': 61.0, 'missing_samples': 60,
           'profile_start_s': 5999.0, 'profile_end_s': 6060.0, 'clock_restarted': False}
    info.update(plant='hardware', starts=[
        {'kind': 'start', 'first_sample': 0},
        {'kind': 'resume', 'first_sample': 6000, 'first_part': 'part_0004', 'gap': gap}])
    (bag / 'trial.json').write_text(json.dumps(info))
    m = write_report(bag, tmp_path / 'r', jobs=1)
    keep = np.ones(tr.t.size, bool)
    keep[list(GAP)] = False
    # the metrics of the recorded samples only; the indices as if the samples were consecutive
    want = trial_metrics(tr.air[keep], tr.ref[keep])
    n = int(keep.sum())
    want.update(performance_indices(np.arange(n, dtype=float), tr.air[keep], tr.ref[keep],
                                    100 * tr.duty[keep]))
    assert m['samples'] == n == tr.t.size - 60
    for k in TRACKING_KEYS + INDEX_KEYS:
        if k != 'medae':
            assert m[k] == pytest.approx(want[k], rel=1e-9), k
    assert m['gap_missing_samples'] == 60 and m['gaps'] == [gap]
    assert m['expected_samples'] == n and set(m['missing_samples'].values()) == {0}
    line = ('gap (resumed after the host was down): chamber time 5999.000 s to 6060.000 s, '
            '61.000 s, 60 samples missing (not in the metrics)')
    assert m['partial'] and m['partial_reasons'] == [line]
    page = (tmp_path / 'r' / 'index.html').read_text()
    assert 'Gap (resumed after the host was down): chamber time 5999.000 s to 6060.000 s' in page
    assert 'samples in the gaps of resumes' in page


def test_the_index_time_axis_takes_each_gap_out():
    plan = Plan(0.0, 1.0, cuts=((100.0, 50.0), (300.0, 20.0)))
    t = np.array([0.0, 99.0, 100.0, 299.0, 300.0, 400.0])
    np.testing.assert_array_equal(plan.index_time(t), [0.0, 99.0, 50.0, 249.0, 230.0, 330.0])
