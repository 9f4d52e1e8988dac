"""LockstepPlant: the plant_sim cycle with the wall time passed in (no clock read, no sleep)."""
import math

import pytest

from peltier_chamber.core.chamber_sim import ChamberSim
from peltier_chamber.core.errors import ConfigError
from peltier_chamber.core.lockstep import Fault, LockstepPlant, Phase


def plant(**kw):
    return LockstepPlant(ChamberSim('fopdt', ambient_c=20.0, initial_air_c=20.0, seed=3), **kw)


def test_a_duty_advances_one_sample_and_only_when_awaited():
    lp = plant(samples=3)
    assert lp.receive_duty(0.5, 0.0).applied_duty is None      # not started: ignored
    r0 = lp.begin(0.0)
    out = lp.receive_duty(0.5, 0.1)
    assert out.applied_duty == 0.5 and out.readings.sample.k == 1 and r0.sample.k == 0
    assert lp.receive_duty(0.5, 0.1).applied_duty is not None  # sample 1's duty
    out = lp.receive_duty(0.2, 0.2)
    assert out.completed and lp.phase is Phase.COMPLETE and lp.sim.k == 3
    assert lp.receive_duty(0.3, 0.3).applied_duty is None      # complete: nothing more


def test_duty_timeout_applies_zero_and_counts():
    lp = plant(duty_timeout_s=2.0)
    lp.begin(10.0)
    assert lp.tick(12.0).applied_duty is None                  # 2.0 s: not yet over
    out = lp.tick(12.001)
    assert out.timed_out and out.applied_duty == 0.0 and lp.duty_timeouts == 1
    assert out.readings.sample.k == 1


def test_a_duty_whose_node_is_there_is_awaited_until_the_stall_timeout():
    # the face loop still publishes duty: a slow graph is waited for, not overridden
    lp = plant(duty_timeout_s=2.0, stall_timeout_s=60.0)
    lp.begin(0.0)
    there = lambda: True                                        # noqa: E731
    assert lp.tick(59.0, there).applied_duty is None
    out = lp.receive_duty(0.25, 59.5)                          # late, but it is the duty
    assert out.applied_duty == 0.25 and not out.timed_out and lp.duty_timeouts == 0
    assert lp.tick(119.5, there).applied_duty is None          # 60.0 s: not yet over
    out = lp.tick(119.501, there)
    assert out.timed_out and out.applied_duty == 0.0 and lp.duty_timeouts == 1


def test_a_duty_whose_node_is_gone_times_out_at_the_duty_timeout():
    lp = plant(duty_timeout_s=2.0, stall_timeout_s=60.0)
    lp.begin(0.0)
    gone = lambda: False                                        # noqa: E731
    assert lp.tick(2.0, gone).applied_duty is None
    assert lp.tick(2.001, gone).timed_out


def test_a_dropped_out_face_reading_is_applied_zero_at_once():
    # no face reading: the face loop has nothing to compute, so no duty will come: 0 on the
    # first tick, no wall time waited (it waited duty_timeout_s, 2 s a sample, before)
    lp = plant(duty_timeout_s=2.0, stall_timeout_s=60.0)
    lp.set_fault('face', 'dropout')
    assert lp.begin(0.0).face_c is None
    out = lp.tick(0.0, lambda: True)
    assert out.timed_out and out.applied_duty == 0.0
    lp.set_fault('face', 'none')
    assert out.readings.face_c is None                         # sample 1 read before the change
    out = lp.tick(0.0, lambda: True)
    assert out.timed_out and out.readings.face_c is not None   # sample 2 has its reading
    assert lp.tick(10.0, lambda: True).applied_duty is None    # so its duty is awaited
    assert lp.duty_timeouts == 2


def test_bad_duties_are_clipped_or_zeroed_and_counted():
    lp = plant()
    lp.begin(0.0)
    assert lp.receive_duty(math.inf, 0.0).applied_duty == 0.0
    out = lp.receive_duty(-2.5, 0.0)
    assert out.applied_duty == -1.0 and 'clipped' in out.duty_note and lp.bad_duties == 2


def test_pacing_holds_each_sample_until_its_wall_time():
    lp = plant(real_time_factor=10.0)                          # 1 s sample = 0.1 s wall
    lp.begin(100.0)
    out = lp.receive_duty(0.0, 100.02)
    assert out.applied_duty == 0.0 and out.readings is None    # sample 1 due at 100.1
    assert lp.tick(100.09).readings is None
    assert lp.tick(100.1).readings.sample.k == 1


def test_injected_faults():
    lp = plant()
    r = lp.begin(0.0)
    good = r.air_c
    lp.set_fault('air', 'stuck')
    assert lp.receive_duty(1.0, 0).readings.air_c == good
    lp.set_fault('air', Fault.NAN)
    assert math.isnan(lp.receive_duty(1.0, 0).readings.air_c)
    lp.set_fault('face', 'dropout')
    assert lp.receive_duty(1.0, 0).readings.face_c is None
    lp.set_fault('air', 'none')
    base = lp.receive_duty(0.0, 0).readings.sample.air_true_c
    lp.set_fault('air', 'spike')
    spiked = lp.receive_duty(0.0, 0).readings
    assert spiked.air_c - spiked.sample.air_true_c == pytest.approx(10.0, abs=0.5)
    assert abs(lp.receive_duty(0.0, 0).readings.air_c - base) < 1.0   # one reading only
    with pytest.raises(ConfigError, match="fault_air = 'smoke'"):
        lp.set_fault('air', 'smoke')
    with pytest.raises(ConfigError, match='real_time_factor'):
        lp.set_real_time_factor(-1.0)
