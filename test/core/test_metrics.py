"""Eqs (23)-(33) against hand calculations."""
import math

import pytest

from peltier_chamber.core.errors import DataError
from peltier_chamber.core.metrics import performance_indices, tracking_metrics


def test_tracking_metrics_by_hand():
    # e = measured - reference = [0, -1, 2, -1]
    m = tracking_metrics([1.0, 1.0, 5.0, 3.0], [1.0, 2.0, 3.0, 4.0])
    assert m['mae'] == pytest.approx(1.0)
    assert m['medae'] == pytest.approx(1.0)
    assert m['mse'] == pytest.approx(1.5)
    assert m['rmse'] == pytest.approx(math.sqrt(1.5))
    assert m['bias'] == pytest.approx(0.0)
    assert m['sd'] == pytest.approx(math.sqrt(6.0 / 3.0))
    assert m['r2'] == pytest.approx(1.0 - 6.0 / 5.0)


def test_indices_by_hand():
    # t in s, time unit 60 s: dt = 1 min; e = [2, 1, 0]; u = [0, 1, 0.5]
    idx = performance_indices([0, 60, 120], [2.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 1.0, 0.5])
    assert idx == pytest.approx({'ise': 5.0, 'iae': 3.0, 'itae': 1.0, 'tv': 1.5})


def test_refuses_mismatched_or_non_finite():
    with pytest.raises(DataError):
        tracking_metrics([1.0, 2.0], [1.0])
    with pytest.raises(DataError):
        tracking_metrics([1.0, float('nan')], [1.0, 2.0])


def test_trial_metrics_leave_out_and_count_invalid_samples():
    from peltier_chamber.core.metrics import trial_metrics
    m = trial_metrics([1.0, float('nan'), 2.0, 4.0], [1.0, 5.0, 2.0, 3.0])
    assert m['invalid_samples'] == 1 and m['samples'] == 4
    assert m['mae'] == pytest.approx(1 / 3, abs=1e-15)
    dead = trial_metrics([float('nan')] * 3, [1.0, 2.0, 3.0])
    assert dead["invalid_samples"] == 3 and math.isnan(dead["mae"])
