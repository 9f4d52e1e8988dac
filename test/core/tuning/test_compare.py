"""Table 7 on the identified plant: what of the paper's comparison holds (see the note)."""
import pytest

from peltier_chamber.core.config import cascade_params, load_models
from peltier_chamber.core.tuning.compare import PAPER_TABLE7, indices_for

SETS = {'ZN': 'baseline-zn', 'CC': 'baseline-cc', 'CHR': 'baseline-chr', 'AMIGO': 'baseline-amigo',
        'SIMC': 'baseline-simc', 'MDPM': 'baseline-mdpm', 'FINAL': 'optimized'}


@pytest.fixture(scope='module')
def results():
    models = load_models()
    return {k: indices_for(cascade_params(name, models=models, air_filter_s=0.0), 'fopdt')
            for k, name in SETS.items()}


@pytest.mark.parametrize('method', ['ZN', 'CC', 'CHR', 'AMIGO', 'SIMC', 'MDPM'])
def test_ise_within_10_percent_of_table7(results, method):
    assert results[method]['ise'] == pytest.approx(PAPER_TABLE7[method]['ise'], rel=0.10)


def test_rankings_that_hold(results):
    six = ['ZN', 'CC', 'CHR', 'AMIGO', 'SIMC', 'MDPM']
    assert min(six, key=lambda m: results[m]['itae']) == 'SIMC'
    assert max(six, key=lambda m: results[m]['tv']) == 'MDPM'
    # on the outer loop's output (face reference) CHR is the smoothest, as Table 7 says
    assert min(six, key=lambda m: results[m]['tv_face_ref']) == 'CHR'
    assert max(six, key=lambda m: results[m]['tv_face_ref']) == 'MDPM'
    for m in six:
        assert results['FINAL']['iae'] < results[m]['iae']
        assert results['FINAL']['itae'] < results[m]['itae']
