"""TEC1-12708 physics: Table 1 from eqs (9)-(11), heat flows and COP (eqs 2-5), Figure 2."""
import numpy as np
import pytest

from peltier_chamber.core.errors import ConfigError
from peltier_chamber.core.plant.peltier import TEC1_12708, TecModule, figure2_curves

M = TecModule.from_datasheet(**TEC1_12708)


def test_table1_to_the_printed_digits():
    assert round(M.r_ohm, 2) == 1.41
    assert round(M.k_w_per_k, 3) == 0.772
    assert round(M.s_v_per_k, 4) == 0.0517
    # hand values: (298-66)*15.4/(298*8.5), 232*15.4*8.5/(2*298*66), 15.4/298
    assert M.r_ohm == pytest.approx(3572.8 / 2533.0, rel=1e-12)
    assert M.k_w_per_k == pytest.approx(30368.8 / 39336.0, rel=1e-12)


def test_flows_obey_eqs_2_to_5():
    i, th, tc = 3.0, 320.0, 280.0
    q_c, q_h, p = M.heat_flows(i, th, tc)
    assert p == pytest.approx(q_h - q_c, abs=1e-12)                       # eq. (4)
    v = i * M.r_ohm + M.s_v_per_k * (th - tc)                             # the drive voltage
    assert p == pytest.approx(v * i, rel=1e-12)                            # eq. (2): P = V I
    assert M.current(v, th, tc) == pytest.approx(i, rel=1e-12)            # eq. (15) inverted
    assert M.cop_cooling(i, th, tc) == pytest.approx(q_c / p)
    assert M.current(1.0, 400.0, 280.0) == 0.0        # back-EMF above the drive: no current


def test_figure2_findings():
    c = figure2_curves(M)
    i, cop, q_c = c['current_a'], c['cop_c'], c['q_c_w']
    peak = i[np.nanargmax(np.where(cop[0] > 0, cop[0], -1))]
    assert 0.10 * 8.5 <= peak <= 0.20 * 8.5              # small dT: COP peaks at ~15 % of I_max
    best = np.nanmax(np.where(cop > 0, cop, np.nan), axis=1)
    assert np.all(np.diff(best) < 0)                       # COP rises as dT falls
    slope = np.gradient(q_c[0], i)
    assert slope[-1] < 0.3 * slope[0]                      # Q_c flattens at high current


def test_bad_datasheet_is_refused_with_the_field():
    with pytest.raises(ConfigError, match='dt_max_k'):
        TecModule.from_datasheet(15.4, 8.5, 300.0, 298.0)
    with pytest.raises(ConfigError, match='i_max'):
        TecModule.from_datasheet(15.4, -1.0, 66.0, 298.0)
