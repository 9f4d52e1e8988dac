"""The nonlinear chamber plant: identification = Table 5, Table 2 side by side, energy balance,
linearisation with python-control, humidity and doors, configuration errors."""
import math
from dataclasses import replace

import control
import numpy as np
import pytest

from peltier_chamber.core.errors import ConfigError
from peltier_chamber.core.plant.physical_plant import (KELVIN, PhysicalPlant, load_plant_params,
                                                       steady_state)
from peltier_chamber.core.tuning.identification import identify_step_test, step_test_on_plant

P = load_plant_params()
# Table 2 (printed) and this plant at the same duties: (I A, T_cell K, T_in K)
TABLE2 = {0.5: (2.37, 344.46, 335.32), -0.5: (2.92, 256.52, 263.00)}
OURS = {0.5: (2.310, 350.29, 324.08), -0.5: (2.821, 262.65, 276.64)}


@pytest.mark.parametrize('duty', [0.5, -0.5])
def test_table2_duties_side_by_side(duty):
    """Table 2 is the paper's model (outer face at ambient); this plant's values at the same
    duties are pinned so regressions show. The air is 11 K cooler when heating and 14 K warmer
    when cooling than printed: Gamma 0.54 instead of Table 2's implied 0.82, and the heatsink
    8.6 K above ambient at -50 % (docs/models.md)."""
    i0, cell0, air0 = OURS[duty]
    ss = steady_state(P, duty)
    assert abs(ss.current_a - i0) <= 0.002
    assert abs(ss.cell_c + KELVIN - cell0) <= 0.01 and abs(ss.air_c + KELVIN - air0) <= 0.01
    printed = TABLE2[duty]
    assert abs(ss.current_a - printed[0]) < 0.11            # the current barely moves
    assert (ss.air_c + KELVIN - printed[2]) * duty < -5.0    # less authority than Table 2
    # and the time-marching plant settles there (no condensation: a dry chamber)
    plant = PhysicalPlant(replace(P, initial_rh=0.0), 20.0)
    for _ in range(30 * 3600):
        plant.step(duty)
    assert abs(plant.cell_c - ss.cell_c) < 0.01 and abs(plant.chamber_air_c - ss.air_c) < 0.01
    assert abs(plant.sink_c - ss.sink_c) < 0.01
    assert abs(plant.current_a - ss.current_a) < 1e-3


def test_energy_balance_every_step_and_relaxation_to_ambient():
    plant = PhysicalPlant(P, 20.0)
    rng = np.random.default_rng(3)
    for d in rng.uniform(-1, 1, 3000):
        plant.step(float(d))
        assert abs(plant.power_w - (plant.heat_rejected_w - plant.heat_absorbed_w)) <= 1e-9
        v = P.v_cc_v * abs(d)
        assert abs(plant.power_w - P.cells * v * plant.current_a) <= 1e-9   # P = V I
    for _ in range(40 * 3600):
        plant.step(0.0)
    assert abs(plant.chamber_air_c - 20.0) < 0.01 and abs(plant.cell_c - 20.0) < 0.01
    assert abs(plant.sink_c - 20.0) < 0.01
    assert plant.power_w == 0.0


def identify(duty_from, duty_to, ambient_c=20.0):
    plant = PhysicalPlant(P, ambient_c)
    t, d, f, a = step_test_on_plant(plant, duty_from=duty_from, duty_to=duty_to,
                                    settle_s=8 * 3600, record_s=4 * 3600)
    return identify_step_test(t, d, f, a), f[-360:].mean()


def test_identification_experiment_gives_table5():
    """The paper's experiment (full-duty steps from 8 h settling, 20 degC ambient) on the
    default plant: Gamma and the Omega's within 10 % of Table 5, tau_air within 15 %,
    tau_heat / tau_cool within 30 %, dead times within 0.3 min."""
    (heat, face_h), (cool, face_c) = identify(-1.0, 1.0), identify(1.0, -1.0)
    gdh, gdc = heat['G_D']['paper'].model, cool['G_D']['paper'].model
    gt = heat['G_T']['least-squares'].model
    assert abs(gt.gain - 0.5441) <= 0.10 * 0.5441
    omega_h, omega_c = face_h - 20.0, 20.0 - face_c          # from the D = 0 state (Table 5)
    assert abs(omega_h - 144.93) <= 0.10 * 144.93
    assert abs(omega_c - 34.67) <= 0.10 * 34.67
    assert abs(gt.tau_s / 60 - 26.85) <= 0.15 * 26.85
    assert abs(gdh.tau_s / 60 - 8.84) <= 0.30 * 8.84
    assert abs(gdc.tau_s / 60 - 18.17) <= 0.30 * 18.17
    assert abs(gt.dead_time_s / 60 - 1.17) <= 0.3
    assert abs(gdh.dead_time_s / 60 - 0.83) <= 0.3
    assert abs(gdc.dead_time_s / 60 - 1.00) <= 0.3
    # the fitted Omegas are the D = +-1 steady states of the model; Gamma is 1/(1 + R AU)
    assert omega_h == pytest.approx(steady_state(P, 1.0).cell_c - 20.0, abs=0.1)
    assert omega_c == pytest.approx(20.0 - steady_state(P, -1.0).cell_c, abs=0.1)
    assert gt.gain == pytest.approx(1 / (1 + P.r_theta_k_per_w * P.au_w_per_k), rel=0.005)
    # the cooling floor: full cooling holds 1.43 degC (Table 5's model: 20 - 0.5441 * 34.67)
    assert steady_state(P, -1.0).air_c == pytest.approx(1.43, abs=0.01)


def linearised(duty0):
    """G_D (duty -> cell) and G_T (cell -> air) at an operating point, by python-control."""
    plant = PhysicalPlant(replace(P, condensation_m3_per_s=0.0), 20.0)
    p = P

    def rhs(t, x, u, params):
        tc, ta, ts = x
        _, p_e, q_in, _, _ = plant.module_flows(float(u[0]), tc, ts)
        r = p.r_theta(tc, ta)
        return [(q_in - (tc - ta) / r) / p.c_cell_j_per_k,
                ((tc - ta) / r - p.au(ta, 20.0) * (ta - 20.0)) / p.c_air_j_per_k,
                (p_e - q_in - (ts - 20.0) / p.r_sink_k_per_w) / p.c_sink_j_per_k]
    sys = control.nlsys(rhs, None, states=3, inputs=1, outputs=3)
    ss = steady_state(P, duty0)
    cell, air = ss.cell_c, ss.air_c
    lin = control.linearize(sys, [cell, air, ss.sink_c], [duty0])
    g = control.ss2tf(lin)
    g_d = control.minreal(g[0, 0], verbose=False)
    g_d_air = control.minreal(g[1, 0], verbose=False)
    return g_d, control.minreal(g_d_air / g_d, verbose=False), (cell, air)


@pytest.mark.parametrize('duty0', [0.5, -0.5])
def test_linearisation_matches_small_steps_of_the_nonlinear_plant(duty0):
    g_d, g_t, (cell, air) = linearised(duty0)
    step = 0.01
    plant = PhysicalPlant(replace(P, condensation_m3_per_s=0.0, initial_rh=0.0), 20.0)
    plant.reset(20.0, face_c=cell, air_c=air)
    plant.sink_c = steady_state(P, duty0).sink_c
    n = 4 * 3600
    d_cell = np.empty(n)
    for k in range(n):
        plant.step(duty0 + step)
        d_cell[k] = plant.cell_c - cell
    t = np.arange(1, n + 1, dtype=float)
    lin = control.forced_response(g_d * step, t, np.ones(n)).outputs
    final = abs(lin[-1])
    assert np.max(np.abs(d_cell - lin)) <= 0.03 * final
    # the static gain of G_T equals the steady-state ratio of the nonlinear plant
    assert control.dcgain(g_t) == pytest.approx((air - 20.0) / (cell - 20.0), rel=0.02)


def test_linearised_models_next_to_table5():
    g_dh, g_th, _ = linearised(0.5)
    g_dc, g_tc, _ = linearised(-0.5)
    # the reduced first-order reading of eq. (20): gain and dominant time constant
    tau = lambda g: -1.0 / max(np.real(control.poles(g))) / 60.0  # noqa: E731
    assert control.dcgain(g_th) == pytest.approx(0.5414, abs=0.001)   # Table 5: 0.5441
    assert 20.0 < tau(g_th) < 35.0                                     # Table 5: 26.85 min
    assert control.dcgain(g_dh) > 0 and control.dcgain(g_dc) > 0       # + duty heats in both


def test_condensation_in_cooling_and_door_openings():
    plant = PhysicalPlant(P, 20.0)
    rh0 = plant.relative_humidity
    for _ in range(3 * 3600):
        plant.step(-1.0)
    assert plant.cell_c < 0 and plant.condensate_kg > 0           # frost on the cold heatsink
    dry_vapour = plant.vapour_kg_m3
    assert dry_vapour < 0.5 * rh0 * 0.0173                           # vapour mostly frozen out
    air_before = plant.chamber_air_c
    plant.door_open = True
    for _ in range(120):                                             # 2 min door opening
        plant.step(-1.0)
    plant.door_open = False
    assert plant.chamber_air_c > air_before + 1.0                    # sensible load
    assert plant.vapour_kg_m3 > dry_vapour                           # latent load


def test_bad_configuration_is_refused_with_the_key(tmp_path):
    src = (load_plant_params.__globals__['Path'](__file__).parents[3] / 'config' /
           'plant.yaml').read_text()
    cases = {
        'c_air_j_per_k: 4217.0': ('c_air_j_per_k: -5.0', 'c_air_j_per_k'),
        'c_cell_j_per_k: 5364.0': ('', 'plant.thermal.c_cell_j_per_k'),
        'mass_kg: 0.0': ('mass_g: 0.0', 'plant.load.mass_g'),
        'au_w_per_k: 1.2 ': ('au_w_per_k: "fast" ', 'plant.thermal.au_w_per_k'),
        'r_k_per_w: 0.055495': ('r_k_per_w: -0.1', 'r_sink_k_per_w'),
        'c_j_per_k: 6000.0': ('c_j_per_k: 0.0', 'c_sink_j_per_k'),
        # not finite, or a bool: refused by the YAML reader, before the dataclass sees it
        'c_air_j_per_k: 4217.0\n': ('c_air_j_per_k: .nan\n',
                                   'plant.thermal.c_air_j_per_k = nan: must be a finite number'),
        'r_k_per_w: 0.055495\n': ('r_k_per_w: .inf\n',
                                 'plant.sink.r_k_per_w = inf: must be a finite number'),
        'au_w_per_k: 1.2': ('au_w_per_k: true', 'plant.thermal.au_w_per_k = True: must be'),
    }
    for old, (new, key) in cases.items():
        assert old in src
        f = tmp_path / 'plant.yaml'
        f.write_text(src.replace(old, new))
        with pytest.raises(ConfigError, match=key.replace('.', r'\.')) as err:
            load_plant_params(f)
        assert str(f) in str(err.value)


SINK = dict(r_sink_k_per_w=0.0555, c_sink_j_per_k=6000.0)


def test_heatsink_node_conserves_energy_every_step():
    """With the outer heatsink as a node, the stored energy of cell, sink and air changes each
    step by exactly P_e minus what leaves through the walls and the heatsink's fan film."""
    p = replace(P, condensation_m3_per_s=0.0, **SINK)
    plant = PhysicalPlant(p, 20.0)
    rng = np.random.default_rng(5)

    def stored():
        return (p.c_cell_j_per_k * plant.cell_c + p.c_sink_j_per_k * plant.sink_c
                + p.c_air_j_per_k * plant.chamber_air_c)
    for d in rng.uniform(-1, 1, 2000):
        e0, ta, ts = stored(), plant.chamber_air_c, plant.sink_c
        plant.step(float(d))
        out = p.au(ta, 20.0) * (ta - 20.0) + (ts - 20.0) / p.r_sink_k_per_w
        assert stored() - e0 == pytest.approx(p.dt_s * (plant.power_w - out), abs=1e-6)
    # in cooling the heatsink runs hot: it carries P_e + the heat pumped out of the chamber
    for _ in range(6 * 3600):
        plant.step(-1.0)
    assert plant.sink_c > 40.0
    ss = steady_state(p, -1.0)
    assert plant.sink_c == pytest.approx(ss.sink_c, abs=0.05)
    assert plant.cell_c == pytest.approx(ss.cell_c, abs=0.05)
    rejected = ss.power_w - ss.heat_into_chamber_w
    assert ss.sink_c - 20.0 == pytest.approx(p.r_sink_k_per_w * rejected, rel=1e-9)


def test_zero_heatsink_resistance_is_the_outer_face_at_ambient():
    """r_sink = 0 is eq. (14) as printed (outer face at T_inf); the heatsink then follows the
    ambient, also when the ambient changes during a run."""
    plant = PhysicalPlant(replace(P, r_sink_k_per_w=0.0), 20.0)
    q = plant.module_flows(-0.5, -16.63, 20.0)
    plant.ambient_c = 25.0                         # as plant_sim's ambient_c parameter does
    assert plant.module_flows(-0.5, -16.63) == pytest.approx(
        plant.module_flows(-0.5, -16.63, 25.0), rel=1e-12)
    for _ in range(10):
        cell = plant.cell_c
        plant.step(-0.5)
    assert plant.heat_into_chamber_w == pytest.approx(
        plant.module_flows(-0.5, cell, 25.0)[2], rel=1e-12)
    hot = PhysicalPlant(replace(P, **SINK), 20.0)
    assert hot.module_flows(-0.5, -16.63, 40.0)[2] > q[2]    # a hotter sink cools less
