"""Table 6 from Table 5 through the Table 3 rules and the MDPM (Table 4)."""
import pytest

from peltier_chamber.core.config import load_models
from peltier_chamber.core.errors import ConfigError
from peltier_chamber.core.tuning.rules import mdpm, tune, tune_all

# Table 6 (Garrido-Lopez et al. 2025): loop -> method -> (Kp, Ti, Td) in minutes
TABLE6 = {
    'C_T': {'ZN': (50.61, 2.34, 0.59), 'CC': (56.69, 2.83, 0.42), 'CHR': (25.31, 26.85, 0.59),
            'AMIGO': (19.35, 6.66, 0.58), 'SIMC': (21.55, 9.36, 0.57), 'MDPM': (32.72, 4.08, 0.30)},
    'C_Dh': {'ZN': (0.09, 1.66, 0.42), 'CC': (0.10, 1.97, 0.29), 'CHR': (0.04, 8.84, 0.42),
             'AMIGO': (0.03, 3.59, 0.41), 'SIMC': (0.04, 6.64, 0.39), 'MDPM': (0.06, 2.68, 0.21)},
    'C_Dc': {'ZN': (0.63, 2.00, 0.50), 'CC': (0.71, 2.41, 0.36), 'CHR': (0.31, 18.17, 0.50),
             'AMIGO': (0.24, 5.30, 0.49), 'SIMC': (0.27, 8.00, 0.48), 'MDPM': (0.41, 3.42, 0.26)},
}
MDPM_WEIGHTS = {'C_T': (0.45, 0.66), 'C_Dh': (0.47, 0.70), 'C_Dc': (0.45, 0.67)}
AUX = {'C_T': (0.05, 0.90, 0.50), 'C_Dh': (0.05, 1.32, 0.50), 'C_Dc': (0.05, 1.06, 0.50)}
S_STAR = {'C_T': -1.102, 'C_Dh': -1.583, 'C_Dc': -1.295}


@pytest.fixture(scope='module')
def table():
    return tune_all(load_models())


@pytest.mark.parametrize('loop', TABLE6)
@pytest.mark.parametrize('method', ['ZN', 'CC', 'CHR', 'AMIGO', 'SIMC', 'MDPM'])
def test_every_cell_of_table6(table, loop, method):
    t = table[loop][method].in_unit(60.0)       # Table 6 is in minutes
    kp, ti, td = TABLE6[loop][method]
    assert t["kp"] == pytest.approx(kp, abs=0.01)
    assert t["ti"] == pytest.approx(ti, abs=0.01)
    assert t["td"] == pytest.approx(td, abs=0.01)
    lam, mu = MDPM_WEIGHTS[loop] if method == 'MDPM' else (0.70, 0.00)
    assert t["lambda"] == pytest.approx(lam, abs=0.01)
    assert t["mu"] == pytest.approx(mu, abs=0.01)
    eta, kb, nu = AUX[loop]
    assert (t["eta"], t["nu"]) == (eta, nu)
    assert t["kb"] == pytest.approx(kb, abs=0.01)


@pytest.mark.parametrize('loop,model', [('C_T', 'G_T'), ('C_Dh', 'G_Dh'), ('C_Dc', 'G_Dc')])
def test_mdpm_dominant_pole(loop, model):
    m = load_models()[model]
    assert mdpm(m.gain, m.tau_min, m.dead_time_min)[-1] == pytest.approx(S_STAR[loop], abs=5e-4)


def test_json_shape(table):
    row = table['C_T']['SIMC'].in_unit(60.0)
    assert list(row) == ['kp', 'ti', 'td', 'lambda', 'mu', 'eta', 'kb', 'nu']


@pytest.mark.parametrize('kappa,T,theta,field', [(1.0, 1.0, 0.0, 'theta'), (1.0, 0.0, 1.0, 'T'),
                                                  (0.0, 1.0, 1.0, 'kappa'), (1.0, 1.0, -2.0, 'theta')])
def test_bad_model_refused_naming_the_value(kappa, T, theta, field):
    with pytest.raises(ConfigError, match=rf'FOPDT.{field} = '):
        tune(kappa, T, theta)
