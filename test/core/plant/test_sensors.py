"""Sensor models: hand values of the NTC divider and ADC window, DS18B20 steps and conversion
delay, SHTC3 accuracy and repeatability, seeding."""
import math

import numpy as np
import pytest

from peltier_chamber.core.errors import ConfigError
from peltier_chamber.core.plant.sensors import (AIR_DS18B20, AIR_SHTC3, FACE_NTC, NtcAdcParams,
                                                SensorParams, make_sensor)


def test_ntc_divider_by_hand():
    p = FACE_NTC
    # 25 degC: R = R25 = 10 k, V = 3.3 * 5.1 / 15.1
    assert p.volts(25.0) == pytest.approx(3.3 * 5.1 / 15.1, rel=1e-12)
    assert p.temperature(p.volts(25.0)) == pytest.approx(25.0, abs=1e-9)
    # one ADC step is worth more at the ends of the window than in the middle
    step = lambda t: p.code_to_c(p.volts(t) / 3.3 * 4095 + 1) - p.code_to_c(p.volts(t) / 3.3 * 4095)  # noqa: E731
    assert 0.02 < step(25.0) < 0.03
    assert step(-15.0) > 2.5 * step(25.0)


def test_ntc_reading_sticks_at_the_adc_window():
    hot = make_sensor(NtcAdcParams(noise_lsb=0.0, r25_tolerance=0.0), seed=1)
    top = FACE_NTC.temperature(FACE_NTC.v_max_v)
    assert 69.0 < top < 71.0
    assert hot.measure(120.0) == pytest.approx(top, abs=1e-9)     # a 120 degC face reads ~70
    assert abs(hot.measure(40.0) - 40.0) < 0.02
    assert math.isnan(hot.measure(float('nan')))


def test_ntc_noise_and_part_tolerance_are_seeded():
    a = [make_sensor(FACE_NTC, seed=5).measure(20.0) for _ in range(3)]
    b = [make_sensor(FACE_NTC, seed=5).measure(20.0) for _ in range(3)]
    assert a == b
    s = make_sensor(FACE_NTC, seed=7)
    r = np.array([s.measure(20.0) for _ in range(5000)])
    assert abs(r.mean() - 20.0) < 0.3            # R25 within 1 %: about +-0.25 degC
    assert 0.02 < r.std() < 0.06                 # 6 LSB / sqrt(16) ~ 1.5 LSB ~ 0.04 degC


def test_ds18b20_steps_delay_and_offset():
    s = make_sensor(AIR_DS18B20, seed=3)
    readings = [s.measure(t) for t in (5.0, 6.0, 7.0)]
    assert all(abs(r / 0.0625 - round(r / 0.0625)) < 1e-9 for r in readings)
    off = readings[0] - 5.0
    assert abs(off) <= 0.5 + 0.0625
    assert readings[2] == pytest.approx(6.0 + off, abs=0.0625)   # converted one sample earlier


def test_shtc3_accuracy_and_repeatability():
    """Repeatability 0.1 degC is 3 sigma of consecutive readings (Sensirion's definition): 1 sigma
    0.0333 with the 0.01 degC steps' sqrt(0.01^2 / 12) on top = 0.0335; 99.7 % of consecutive
    readings of a constant air within +-0.1 degC of their mean."""
    offsets = []
    for seed in range(40):
        s = make_sensor(AIR_SHTC3, seed)
        r = np.array([s.measure(4.0) for _ in range(2000)])
        assert 0.030 < r.std() < 0.037
        assert np.mean(np.abs(r - r.mean()) <= 0.1 + 0.005) > 0.99
        offsets.append(r.mean() - 4.0)
    assert max(map(abs, offsets)) <= 0.2 + 0.01 and np.std(offsets) > 0.05


def test_bad_sensor_parameters_are_refused_with_the_field():
    with pytest.raises(ConfigError, match='noise_sd_c'):
        SensorParams(noise_sd_c=-1.0)
    with pytest.raises(ConfigError, match='v_min_v'):
        NtcAdcParams(v_min_v=3.0)
