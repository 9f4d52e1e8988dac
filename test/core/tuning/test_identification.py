"""FOPDT identification from step data."""
import numpy as np
import pytest

from peltier_chamber.core.errors import DataError
from peltier_chamber.core.tuning.identification import (fit_least_squares, fit_step_paper,
                                                        simulate_fopdt)

H = 1.0


def step_data(duration_s, kappa=2.0, tau_s=600.0, theta_s=45.0, noise=0.1, seed=0):
    t = np.arange(0.0, duration_s, H)
    u = np.where(t >= 100.0, 10.0, 0.0)
    y = 20.0 + simulate_fopdt(u, H, kappa, tau_s, theta_s)
    return t, u, y + np.random.default_rng(seed).normal(0.0, noise, t.size)


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_least_squares_recovers_kappa_T_theta_under_noise(seed):
    fit = fit_least_squares(*step_data(4000.0, seed=seed))
    assert fit.model.gain == pytest.approx(2.0, rel=0.02)
    assert fit.model.tau_s == pytest.approx(600.0, rel=0.02)
    assert abs(fit.model.dead_time_s - 45.0) < 0.05 * 60
    assert fit.rmse == pytest.approx(0.1, rel=0.1)   # residual is the noise


def test_fractional_dead_time_is_resolved():
    fit = fit_least_squares(*step_data(4000.0, theta_s=37.4, noise=0.0))
    assert fit.model.dead_time_s == pytest.approx(37.4, abs=0.05)


def test_paper_procedure_gain_and_bias_of_ignoring_the_delay():
    fit = fit_step_paper(*step_data(4000.0))
    assert fit.model.gain == pytest.approx(2.0, rel=0.02)
    assert fit.model.tau_s > 600.0       # the delay ignored in stage 1 inflates T
    assert 30.0 < fit.model.dead_time_s < 90.0


@pytest.mark.parametrize('fit', [fit_least_squares, fit_step_paper])
def test_data_that_never_settles_is_refused(fit):
    with pytest.raises(DataError, match='does not reach steady state'):
        fit(*step_data(900.0))


def test_noise_drowned_step_is_refused():
    t, u, y = step_data(4000.0, kappa=0.001, noise=0.5)
    with pytest.raises(DataError, match='too noisy'):
        fit_least_squares(t, u, y)


def test_no_step_is_refused():
    t = np.arange(0.0, 100.0)
    with pytest.raises(DataError, match='never changes'):
        fit_least_squares(t, np.zeros_like(t), np.zeros_like(t))
