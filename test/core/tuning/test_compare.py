"""Table 7 on the identified plant: what of the paper's comparison holds (see the note)."""
import pytest

from peltier_chamber.core.config import cascade_params, load_models
from peltier_chamber.core.tuning.compare import PAPER_TABLE7, indices_for

SETS = {'ZN': 'baseline-zn', 'CC': 'baseline-cc', 'CHR': 'baseline-chr', 'AMIGO': 'baseline-amigo',
        'SIMC': 'baseline-simc', 'MDPM': 'baseline-mdpm', 'FINAL': 'optimized'}


@pytest.fixture(scope='module')
def results():
    """As ``peltier-chamber compare``: the rules' PIDs without Smith predictors (Table 7)."""
    models = load_models()
    return {k: indices_for(cascade_params(name, models=models, smith_predictor=False), 'fopdt')
            for k, name in SETS.items()}


@pytest.fixture(scope='module')
def with_smith():
    models = load_models()
    return {k: indices_for(cascade_params(name, models=models, air_filter_s=0.0), 'fopdt')
            for k, name in SETS.items()}


@pytest.mark.parametrize('method', ['ZN', 'CC', 'CHR', 'AMIGO', 'SIMC', 'MDPM'])
def test_ise_within_10_percent_of_table7(results, method):
    assert results[method]['ise'] == pytest.approx(PAPER_TABLE7[method]['ise'], rel=0.10)


def test_the_papers_ranking_holds(results):
    """Table 7: SIMC has the lowest IAE and ITAE of the six initial sets, CHR the lowest TV,
    MDPM the highest; the final (Table 8) set has lower IAE and ITAE than all six."""
    six = ['ZN', 'CC', 'CHR', 'AMIGO', 'SIMC', 'MDPM']
    assert min(six, key=lambda m: results[m]['iae']) == 'SIMC'
    assert min(six, key=lambda m: results[m]['itae']) == 'SIMC'
    assert min(six, key=lambda m: results[m]['tv']) == 'CHR'
    assert max(six, key=lambda m: results[m]['tv']) == 'MDPM'
    for m in six:
        assert results['FINAL']['iae'] < results[m]['iae']
        assert results['FINAL']['itae'] < results[m]['itae']


@pytest.mark.parametrize('method', ['ZN', 'CC', 'CHR', 'AMIGO', 'SIMC'])
def test_iae_within_15_percent_of_table7(results, method):
    assert results[method]['iae'] == pytest.approx(PAPER_TABLE7[method]['iae'], rel=0.15)


def test_the_smith_predictors_remove_the_aggressive_sets_oscillation(results, with_smith):
    """With the predictors every set tracks better (the reason Table 7 cannot have used them:
    its ZN / CC ITAE of about 30,000 is the oscillation they remove)."""
    for m in ('ZN', 'CC'):
        assert with_smith[m]['itae'] < 0.5 * results[m]['itae']
    assert with_smith['MDPM']['itae'] < 0.9 * results['MDPM']['itae']
    six = ['ZN', 'CC', 'CHR', 'AMIGO', 'SIMC', 'MDPM']
    assert min(six, key=lambda m: with_smith[m]['itae']) == 'SIMC'
    assert max(six, key=lambda m: with_smith[m]['tv']) == 'MDPM'
    assert min(six, key=lambda m: with_smith[m]['tv_face_ref']) == 'CHR'
