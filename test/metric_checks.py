"""One check of streamed tracking metrics against the exact array form (eqs. 24-31)."""
import pytest

from peltier_chamber.core.metrics import MEDAE_BIN_C

EXACT_KEYS = ('mae', 'mse', 'rmse', 'bias', 'sd', 'r2')


def assert_streamed_metrics(got: dict, exact: dict, rel: float = 1e-9, abs_: float = 1e-12):
    """Every streamed metric equals the exact one to ``rel``; the median of eq. (28) comes from
    a histogram and is within half a bin. + 1e-12: an exact median on a bin edge is half a bin
    from the bin centre in real numbers, 0.0005000000000000004 in floats."""
    for key in EXACT_KEYS:
        assert got[key] == pytest.approx(exact[key], rel=rel, abs=abs_), key
    assert abs(got['medae'] - exact['medae']) <= MEDAE_BIN_C / 2 + 1e-12, \
        (got['medae'], exact['medae'])
