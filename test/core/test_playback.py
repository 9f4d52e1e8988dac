"""Playback: the pausable profile clock of the reference player and the engine (hand-computed)."""
import math

import numpy as np
import pytest

from peltier_chamber.core.errors import PeltierChamberError
from peltier_chamber.core.playback import Mode, Playback, PreconditionParams
from peltier_chamber.core.profiles import Profile

RAMP = Profile(np.array([0.0, 100.0]), np.array([0.0, 10.0]), 'ramp')   # 0.1 °C/s


def test_profile_clock_stands_still_while_paused_or_manual():
    pb = Playback(RAMP)
    assert [pb.advance(t) for t in (0.0, 10.0, 20.0)] == [0.0, 1.0, 2.0]
    pb.pause()
    assert [pb.advance(t) for t in (30.0, 40.0)] == [2.0, 2.0]
    pb.resume()
    assert pb.advance(50.0) == pytest.approx(3.0)           # 20 s paused: profile time 30 s
    pb.set_manual(7.5)
    assert pb.advance(60.0) == 7.5 and pb.mode is Mode.MANUAL
    pb.resume()
    assert pb.advance(70.0) == pytest.approx(4.0)           # 40 s of holds in all
    assert pb.profile_time_s == pytest.approx(40.0)


def test_same_time_twice_or_backwards_is_not_played():
    pb = Playback(RAMP)
    assert pb.advance(5.0) == 0.0                            # the first sample is profile time 0
    assert pb.advance(5.0) is None and pb.advance(4.0) is None
    assert pb.advance(6.0) == pytest.approx(0.1)


def test_completion_is_reported_once_and_the_last_value_held():
    pb = Playback(RAMP)
    flags = []
    for t in range(0, 131, 10):
        pb.advance(float(t))
        flags.append(pb.completed_now)
    assert flags.count(True) == 1 and flags.index(True) == 10   # at t = 100 s
    assert pb.value == 10.0 and pb.mode is Mode.COMPLETE


def test_load_starts_the_new_profile_at_its_start_or_waits():
    pb = Playback(RAMP)
    pb.advance(0.0)
    pb.advance(50.0)
    pb.load(Profile(np.array([0.0, 100.0]), np.array([20.0, 30.0])), start_now=False)
    assert pb.advance(60.0) == 5.0 and pb.mode is Mode.PAUSED   # holds the value it had
    assert pb.advance(65.0) == 5.0
    pb.resume()
    # the new profile's time 0 is the held sample at 65 s; an interval plays when the sample
    # that ends it plays
    assert pb.advance(70.0) == pytest.approx(20.5) and pb.advance(75.0) == pytest.approx(21.0)
    with pytest.raises(PeltierChamberError, match='interpolation'):
        pb.load(RAMP, 'cubic')


def test_series_equals_advance_sample_by_sample():
    t = np.arange(0.0, 131.0)
    fast = Playback(RAMP, 'linear').series(t)
    pb = Playback(RAMP, 'linear')
    slow = np.array([pb.advance(x) for x in t])
    assert np.array_equal(fast, slow)


def test_precondition_holds_the_first_reference_until_settled():
    pc = PreconditionParams(enabled=True, tolerance_c=0.2, hold_s=30.0, timeout_s=1e6,
                            filter_s=1e-9,      # no filter: the raw air decides
                            lead_s=0.0)         # the profile starts on the settled sample
    pb = Playback(Profile(np.array([0.0, 100.0]), np.array([4.0, 14.0])), precondition=pc)
    air = [9.0] * 10 + [4.1] * 40                 # within 0.2 °C from t = 10 s
    values = [pb.advance(float(t), a) for t, a in enumerate(air)]
    assert values[:41] == [4.0] * 41              # held while settling: 10 s out, then 30 s in
    assert pb.profile_start_s == 40.0             # settled for 30 s at t = 40 s
    assert values[41] == pytest.approx(4.1)       # 1 s into the profile
    assert not pb.precondition_timed_out


def test_precondition_gives_up_at_its_timeout_and_says_so():
    pc = PreconditionParams(enabled=True, hold_s=30.0, timeout_s=50.0, lead_s=0.0)
    pb = Playback(RAMP, precondition=pc)
    for t in range(0, 60):
        pb.advance(float(t), math.nan)            # no finite air: never settled
    assert pb.profile_start_s == 50.0 and pb.precondition_timed_out


def test_a_settled_chamber_announces_the_start_lead_s_ahead_in_the_preview():
    """Settled at 40 s with 10-s samples, the 25-s lead is rounded up to 30 s (whole samples:
    the start is a sample) and the start announced for 70 s: the first reference is held until
    then whatever the air does, the preview shows the profile from 70 s on, and the profile
    clock reads 0 at 70 s."""
    pc = PreconditionParams(enabled=True, tolerance_c=0.2, hold_s=30.0, timeout_s=1e6,
                            filter_s=1e-9, lead_s=25.0)
    pb = Playback(Profile(np.array([0.0, 100.0]), np.array([4.0, 14.0])), precondition=pc)
    for t in (0.0, 10.0, 20.0, 30.0, 40.0):      # in the band from 10 s: settled at 40 s
        assert pb.advance(t, 4.1 if t else 9.0) == 4.0
        assert pb.ahead_clock_s is None or t == 40.0    # not known before the announcement
    assert pb.mode is Mode.PRECONDITION and pb.start_at_s == 70.0
    assert pb.profile_start_s is None               # announced, not started
    assert pb.ahead_clock_s == -30.0                # the trace is 30 s ahead
    # the preview from 40 s, 10-s spacing: held to 70 s, then profile times 10, 20 s
    np.testing.assert_allclose(pb.preview(6, 10.0), [4.0, 4.0, 4.0, 4.0, 5.0, 6.0])
    assert 'starts at t = 70 s' in pb.status()[0]
    assert pb.advance(50.0, 9.0) == 4.0             # out of the band: the start is kept
    assert pb.advance(60.0, 9.0) == 4.0
    assert pb.start_at_s == 70.0
    assert pb.advance(70.0, 9.0) == 4.0             # profile time 0
    assert pb.mode is Mode.PROFILE and pb.profile_start_s == 70.0
    assert pb.advance(80.0) == pytest.approx(5.0)
    assert pb.profile_time_s == pytest.approx(10.0)
    assert pb.ahead_clock_s == pytest.approx(10.0)
    # a sample time that jitters: the profile starts on the first sample at or after the
    # announced time, at profile time 0 (profile_start_s is always a sample's time)
    pb = Playback(Profile(np.array([0.0, 100.0]), np.array([4.0, 14.0])), precondition=pc)
    for t in (0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 69.0, 73.0):
        pb.advance(t, 4.1 if t else 9.0)
    assert pb.start_at_s == 70.0 and pb.profile_start_s == 73.0 and pb.profile_time_s == 0.0


def test_a_timed_out_preconditioning_announces_its_start_too():
    pc = PreconditionParams(enabled=True, hold_s=30.0, timeout_s=50.0, lead_s=20.0)
    pb = Playback(RAMP, precondition=pc)
    for t in range(0, 80):
        pb.advance(float(t), math.nan)
    assert pb.profile_start_s == 70.0 and pb.precondition_timed_out
    assert pb.profile_time_s == 9.0


def test_precondition_judges_the_filtered_air():
    pc = PreconditionParams(enabled=True, tolerance_c=0.2, hold_s=100.0, filter_s=10.0)
    pb = Playback(Profile(np.array([0.0, 1e4]), np.array([4.0, 4.0])), precondition=pc)
    # alternating +-0.3 °C around the reference: every raw reading is out of the band, the
    # 10-s filter's swing is 0.3 * (1 - a)/(1 + a) = 0.015 °C (a = exp(-0.1)), well inside
    for t in range(0, 400):
        pb.advance(float(t), 4.0 + (0.3 if t % 2 else -0.3))
    assert pb.start_at_s is not None and pb.start_at_s < 200.0 + pc.lead_s


@pytest.mark.parametrize('field', ['tolerance_c', 'hold_s', 'timeout_s', 'filter_s', 'lead_s'])
def test_precondition_params_are_validated(field):
    with pytest.raises(PeltierChamberError, match=field):
        PreconditionParams(**{field: -1.0})


def test_preview_is_what_the_playback_will_play():
    pb = Playback(RAMP)
    pb.advance(0.0)
    pb.advance(30.0)
    ahead = pb.preview(5, 20.0)                   # profile times 30, 50, 70, 90, 110 -> held
    np.testing.assert_allclose(ahead, [3.0, 5.0, 7.0, 9.0, 10.0])
    later = [pb.advance(t) for t in (50.0, 70.0, 90.0, 110.0)]
    np.testing.assert_allclose(later, ahead[1:])  # and it did play that
    pb2 = Playback(RAMP)
    pb2.advance(0.0)
    pb2.set_manual(6.5)
    pb2.advance(1.0)
    assert pb2.preview(3, 10.0).tolist() == [6.5, 6.5, 6.5]


def restarted(pb, t_s, elapsed_wall_s=math.nan):
    """A new playback continuing ``pb``'s snapshot at its first sample ``t_s``."""
    snap = pb.snapshot()
    new = Playback(RAMP)
    return new, new.restore(snap, t_s, elapsed_wall_s)


def test_a_snapshot_continues_the_profile_clock_across_a_restart():
    pb = Playback(RAMP)
    assert pb.snapshot() is None                             # nothing played yet
    [pb.advance(t) for t in (100.0, 110.0)]                  # the profile started at 100 s
    pb.pause()
    [pb.advance(t) for t in (120.0, 130.0)]                  # paused 20 s at profile time 10 s
    pb.resume()
    assert pb.advance(140.0) == pytest.approx(2.0)           # profile time 20 s
    snap = pb.snapshot()
    assert snap == {'mode': 'profile', 'profile_time_s': pytest.approx(20.0),
                    'chamber_time_s': 140.0, 'hold_c': pytest.approx(1.0),
                    'profile_start_s': 100.0, 'profile': 'ramp',
                    'profile_sha256': RAMP.sha256, 'interpolation': 'linear'}
    # down from 140 s to 175 s: the clock ran on, profile time 55 s at 175 s
    new, now = restarted(pb, 175.0)
    assert now == pytest.approx(55.0)
    assert new.advance(175.0) == pytest.approx(5.5) and new.profile_start_s == 100.0
    assert new.advance(185.0) == pytest.approx(6.5) and new.mode is Mode.PROFILE
    # the chamber clock restarted (a device reboot: 3 s), 40 s of wall time since the snapshot
    new, now = restarted(pb, 3.0, 40.0)
    assert now == pytest.approx(60.0) and new.advance(3.0) == pytest.approx(6.0)
    assert new.advance(13.0) == pytest.approx(7.0)
    assert new.profile_start_s == pytest.approx(3.0 - 60.0)   # on the new clock
    new, now = restarted(pb, 3.0, -5.0)                       # the host's clock stepped back
    assert now == pytest.approx(20.0)


def test_a_snapshot_keeps_a_pause_or_a_manual_hold_and_the_end():
    pb = Playback(RAMP)
    [pb.advance(t) for t in (0.0, 30.0)]
    pb.pause()
    pb.advance(40.0)
    new, now = restarted(pb, 500.0)                          # paused: the clock stood still
    assert now == pytest.approx(30.0)
    assert [new.advance(t) for t in (500.0, 510.0)] == [pytest.approx(3.0)] * 2
    new.resume()
    assert new.advance(520.0) == pytest.approx(3.0 + 1.0)    # on from 30 s: 10 s later
    pb.set_manual(-2.5)
    pb.advance(50.0)
    new, _ = restarted(pb, 900.0)
    assert new.mode is Mode.MANUAL and new.advance(900.0) == -2.5
    new.resume()
    assert new.advance(910.0) == pytest.approx(4.0)          # 30 s + the 10 s since resume
    pb.resume()
    [pb.advance(t) for t in (60.0, 200.0)]
    assert pb.mode is Mode.COMPLETE
    new, _ = restarted(pb, 300.0)
    assert new.advance(300.0) == 10.0 and new.mode is Mode.COMPLETE and new.completed_now


def test_the_announced_start_is_a_sample_with_a_sample_time_that_is_not_exact():
    """0.1-s samples as floats (k * 0.1 is not exact): settled at 0.5 s, 1.5 s of lead is 15
    samples, and the profile starts on the sample at 2.0 s, at profile time 0."""
    pc = PreconditionParams(enabled=True, tolerance_c=0.2, hold_s=0.5, timeout_s=1e6,
                            filter_s=1e-9, lead_s=1.5)
    pb = Playback(Profile(np.array([0.0, 100.0]), np.array([4.0, 14.0])), precondition=pc)
    times = [k * 0.1 for k in range(60)]
    for t in times:
        pb.advance(t, 4.0)
    assert pb.profile_start_s == times[20] and pb.profile_time_s == pytest.approx(3.9, abs=1e-9)
