"""reference_player's ``infeasible_ahead`` (nodes/reference_player.py), samples fed straight
into the node in lockstep (no graph, no wall-time race): from a plan file at the first sample;
from its planning child at the first sample after the child has ended (the test waits for the
child, then feeds time); a new profile re-plans; a child that fails is a WARN, not a flag."""
import json
import sys

import pytest
import rclpy
from builtin_interfaces.msg import Time
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

from peltier_chamber.core.planning import InfeasibleAhead, PlanError, plan_profile
from peltier_chamber.core.profiles import load_profile
from peltier_chamber.nodes.reference_player import ReferencePlayer
from peltier_chamber_msgs.srv import LoadProfile
from std_srvs.srv import Trigger

# the plan CLI's trace: 8 degC, a dip to -3 degC (below the cooling floor at 20 degC ambient)
# for 50 min, back to 6 degC: the dip and the rise after it are segments the plan cannot follow
from test.core.planning.test_plan_cli import PROFILE as DIP  # noqa: E402
# a rise to 45 degC and back, later in the trace: another segment
RISE = 'time_s,temperature_c\n0,20\n3600,20\n3660,45\n5400,45\n5460,20\n10800,20\n'
AHEAD_S = 1800.0
TIMES = [60.0 * k for k in range(0, 181)]       # 3 h of samples, one a minute


@pytest.fixture
def ctx():
    c = rclpy.Context()
    rclpy.init(context=c)
    yield c
    rclpy.try_shutdown(context=c)


class Recorder:
    def __init__(self):
        self.values = []

    def publish(self, msg):
        self.values.append(msg.data)


def make_player(ctx, profile, **params):
    node = ReferencePlayer(namespace='/chamber', context=ctx, parameter_overrides=[
        Parameter('use_sim_time', value=True), Parameter('profile', value=str(profile)),
        Parameter('infeasible_ahead_s', value=AHEAD_S)]
        + [Parameter(k, value=v) for k, v in params.items()])
    node._infeasible_pub = Recorder()
    return node


def feed(node, times):
    """One /clock per time; what infeasible_ahead published at each (None: nothing)."""
    out = []
    for t in times:
        before = len(node._infeasible_pub.values)
        node._on_clock(Clock(clock=Time(sec=int(t), nanosec=round((t % 1) * 1e9))))
        new = node._infeasible_pub.values[before:]
        assert len(new) <= 1
        out.append(new[0] if new else None)
    return out


def expected(profile_path, times, first):
    """The plan's flag at each time (profile time = chamber time here): its value at the
    index ``first`` and at every change after it, None elsewhere."""
    flag = InfeasibleAhead(plan_profile(load_profile(profile_path)).infeasible, AHEAD_S)
    want, last = [], None
    for i, t in enumerate(times):
        v = flag(t) if i >= first else None
        want.append(v if v is not None and v != last else None)
        last = v if v is not None else last
    return want


@pytest.fixture
def dip(tmp_path):
    p = tmp_path / 'dip.csv'
    p.write_text(DIP)
    return p


def test_a_plan_file_holds_from_the_first_sample(ctx, dip, tmp_path):
    plan = tmp_path / 'plan.json'
    plan.write_text(json.dumps(plan_profile(load_profile(dip)).to_dict(trajectories=False)))
    node = make_player(ctx, dip, plan_file=str(plan))
    try:
        assert node._plan_proc is None                     # no child: the file is the plan
        got = feed(node, TIMES)
        want = expected(dip, TIMES, 0)
        assert got == want
        # the plan cannot follow 720-4860 s (the descent to -3 degC, begun early) nor
        # 5340-5460 s (the rise to 6 degC): within 30 min from the first sample, so true there,
        # false from the first sample after 5460 s (5520 s)
        assert [(TIMES[i], v) for i, v in enumerate(got) if v is not None] == [
            (0.0, True), (5520.0, False)]
    finally:
        node.destroy_node()


def test_a_plan_file_of_another_trace_stops_the_node(ctx, dip, tmp_path):
    rise = tmp_path / 'rise.csv'
    rise.write_text(RISE)
    plan = tmp_path / 'plan.json'
    plan.write_text(json.dumps(plan_profile(load_profile(rise)).to_dict(trajectories=False)))
    with pytest.raises(PlanError, match=rf'plan {plan}: profile_sha256 .* is not the trace '
                       rf'played \({dip}: '):
        make_player(ctx, dip, plan_file=str(plan))
    with pytest.raises(PlanError, match=r"ambient_c 20.0 degC, the player assumes 25.0 degC"):
        make_player(ctx, rise, plan_file=str(plan), plan_ambient_c=25.0)
    with pytest.raises(PlanError, match=rf'plan {tmp_path / "none.json"}: cannot be read'):
        make_player(ctx, rise, plan_file=str(tmp_path / 'none.json'))


def test_the_planning_child_then_a_new_profile(ctx, dip, tmp_path):
    node = make_player(ctx, dip)
    try:
        child = node._plan_proc
        assert child is not None and child.args[1:4] == ['-m', 'peltier_chamber', 'plan']
        assert child.wait(timeout=300) == 0           # lockstep: the test waits, then feeds
        got = feed(node, TIMES[:90])
        assert got == expected(dip, TIMES[:90], 0) and got[0] is True
        assert node._plan_status == 'ready' and node._plan_proc is None
        # another trace: false at once, then its own plan from the first sample after its child
        rise = tmp_path / 'rise.csv'
        rise.write_text(RISE)
        res = node._on_load(LoadProfile.Request(path=str(rise), start_now=True),
                            LoadProfile.Response())
        assert res.success, res.message
        assert node._infeasible_pub.values[-1] is False
        assert node._plan_proc.wait(timeout=300) == 0
        n = len(node._infeasible_pub.values)
        got = feed(node, [TIMES[90] + t for t in TIMES])   # the new profile starts at 90 min
        flag = InfeasibleAhead(plan_profile(load_profile(rise)).infeasible, AHEAD_S)
        changes = [flag(t) for t in TIMES]
        want = [v if (i == 0 and v is not False) or (i > 0 and v != changes[i - 1]) else None
                for i, v in enumerate(changes)]
        assert got == want and True in got and node._infeasible_pub.values[n:][-1] is False
    finally:
        node.destroy_node()


def test_a_pre_conditioned_player_flags_on_the_announced_clock(ctx, dip):
    """Pre-conditioning (settled after 60 s, the start announced 600 s ahead): the plan is made
    with that lead, the flag is false while the chamber settles (it was true from the first
    sample, for a segment 30 min into a profile not yet started), and from the announcement on
    it is the plan's flag on the clock of the announced start (negative during the lead)."""
    from peltier_chamber.core.planning import PlanParams
    node = make_player(ctx, dip, precondition=True, precondition_hold_s=60.0,
                       precondition_filter_s=0.001, precondition_lead_s=600.0)
    try:
        child = node._plan_proc
        assert child.args[-2:] == ['--lead-s', '600.0']
        assert child.wait(timeout=300) == 0
        got = {}
        for t in range(0, 1500):
            before = len(node._infeasible_pub.values)
            node._on_clock(Clock(clock=Time(sec=t)))
            node._air_of(t * 10**9, 8.0)                  # at the first reference: settles
            new = node._infeasible_pub.values[before:]
            if new:
                got[t] = new[-1]
        start = node.playback.start_at_s
        assert start is not None and 600.0 < start < 700.0
        announced = start - 600.0
        flag = InfeasibleAhead(plan_profile(load_profile(dip), params=PlanParams(
            lead_s=600.0)).infeasible, AHEAD_S)
        assert got[0] is False and all(v is False for t, v in got.items() if t < announced)
        want, last = {}, False
        for t in range(int(announced), 1500):
            v = flag(t - start)
            if v != last:
                want[t] = last = v
        assert {t: v for t, v in got.items() if t >= announced} == want and True in want.values()
    finally:
        node.destroy_node()


def test_a_child_that_fails_is_a_warn_and_no_flag(ctx, dip, monkeypatch):
    monkeypatch.setattr(sys, 'executable', '/bin/false')     # the child exits 1, says nothing
    node = make_player(ctx, dip)
    try:
        assert node._plan_proc.wait(timeout=60) == 1
        assert feed(node, TIMES[:5]) == [None] * 5
        assert node._plan_status == 'failed'
        assert node._notice[0] == ('no plan: peltier-chamber plan exit 1; infeasible_ahead is '
                                   'not published')
    finally:
        node.destroy_node()


def test_the_start_handshake_waits_for_the_plan(ctx, dip, tmp_path, monkeypatch):
    """No lockstep_ready while the planning child runs (a lockstep trial would otherwise start
    without infeasible_ahead and pass its first segments before the plan is made); said once
    it has ended. The child here is a stand-in that sleeps; the outputs' own wait is set to 0
    (no subscriber in this test)."""
    sleeper = tmp_path / 'sleeper'
    sleeper.write_text('#!/bin/sh\nsleep 60\n')
    sleeper.chmod(0o755)
    monkeypatch.setattr(sys, 'executable', str(sleeper))
    node = make_player(ctx, dip)
    try:
        said = node._ready._pub = Recorder()
        node._ready._give_up_s = 0.0
        node._ready._check()
        assert said.values == [] and node._plan_proc.poll() is None
        node._plan_proc.kill()
        node._plan_proc.wait()
        node._ready._check()
        assert said.values == ['reference_player']
    finally:
        node.destroy_node()


def test_the_plan_leaves_no_file_behind(ctx, dip):
    """The plan's JSON and stderr are unlinked temporary files (no name on disk while the
    child writes them), so a player killed mid-plan leaves nothing (each start made a
    directory of its own before, which a killed player never removed)."""
    import os
    node = make_player(ctx, dip)
    try:
        assert [os.fstat(f.fileno()).st_nlink for f in (node._plan_out, node._plan_err)] == [0, 0]
        assert node._plan_proc.wait(timeout=300) == 0
        assert feed(node, TIMES[:2])[0] is True          # the plan read from that file
    finally:
        node.destroy_node()


# --- restart from the state file ---------------------------------------------------------------
RAMP = 'time_s,temperature_c\n0,0\n1000,10\n'          # 0.01 degC per second of profile time


class References(Recorder):
    def publish(self, msg):
        self.values.append(round(msg.temperature, 9))


def player_with_state(ctx, profile, state, **params):
    node = make_player(ctx, profile, state_file=str(state), infeasible_ahead_s=0.0, **params)
    node._pub = References()
    node._start_pub = Recorder()
    return node


def play(node, times):
    before = len(node._pub.values)
    for t in times:
        node._on_clock(Clock(clock=Time(sec=int(t))))
    return node._pub.values[before:]


def test_a_restarted_player_continues_its_trace_its_pause_and_its_loaded_profile(ctx,
                                                                                  tmp_path):
    ramp = tmp_path / 'ramp.csv'
    ramp.write_text(RAMP)
    state = tmp_path / 'player.state.json'
    a = player_with_state(ctx, ramp, state)
    assert play(a, [100, 110, 120]) == [0.0, 0.1, 0.2]        # the profile starts at 100 s
    assert json.loads(state.read_text())['profile_start_s'] == 100.0
    a.destroy_node()                                          # killed at 120 s
    b = player_with_state(ctx, ramp, state)                   # the same command line
    # down 120 s to 300 s: the trace ran on (profile time 200 s at 300 s), same start
    assert play(b, [300, 310]) == [2.0, 2.1] and b._start_pub.values == [100.0]
    assert b._diag.values['restarted_from'] == str(state)
    b._on_pause(None, Trigger.Response())
    assert play(b, [320, 330]) == [2.1, 2.1]
    b.destroy_node()
    c = player_with_state(ctx, ramp, state)
    assert play(c, [900, 910]) == [2.1, 2.1]                  # still paused at 210 s
    c._on_resume(None, Trigger.Response())
    assert play(c, [920]) == [2.2]                            # on from 210 s, 10 s later
    rise = tmp_path / 'rise.csv'
    rise.write_text('time_s,temperature_c\n0,20\n100,30\n')
    res = c._on_load(LoadProfile.Request(path=str(rise), start_now=True), LoadProfile.Response())
    assert res.success and play(c, [930, 940]) == [20.0, 21.0]
    c.destroy_node()
    d = player_with_state(ctx, ramp, state)                   # the loaded profile goes on
    assert play(d, [960]) == [23.0] and d.playback.profile.source == str(rise)
    d.destroy_node()
    # its file changed meanwhile: a WARN, and this node's own profile from its start
    rise.write_text('time_s,temperature_c\n0,25\n100,30\n')
    e = player_with_state(ctx, ramp, state)
    assert e._notice[0].startswith(f'state file {state}: its profile cannot be played again '
                                   f'({rise} has other samples now): the profile starts afresh')
    assert play(e, [1000, 1010]) == [0.0, 0.1]
    e.destroy_node()
    state.write_text('{"mode": "profile"')
    f = player_with_state(ctx, ramp, state)
    assert f._notice[0].startswith(f'state file {state}: unreadable (')
    assert play(f, [5, 15]) == [0.0, 0.1]
    f.destroy_node()


def test_a_restart_keeps_commands_given_before_its_first_sample_and_its_clock(ctx, tmp_path,
                                                                              monkeypatch):
    import types
    from peltier_chamber.nodes import reference_player
    ramp = tmp_path / 'ramp.csv'
    ramp.write_text(RAMP)
    state = tmp_path / 'player.state.json'
    # a resumed player (start_profile_time_s: profile 500 s at chamber time 1000 s) takes its
    # first snapshot at its first sample
    a = player_with_state(ctx, ramp, state, start_profile_time_s=500.0,
                          start_chamber_time_s=1000.0)
    assert play(a, [1000, 1010]) == [5.0, 5.1]
    snap = json.loads(state.read_text())
    assert (snap['profile_time_s'], snap['chamber_time_s']) == (500.0, 1000.0)
    a.destroy_node()
    # restarted with the same command line: the state wins over start_*; a pause asked for
    # before the first sample comes after the trial is placed (not lost under the restore)
    b = player_with_state(ctx, ramp, state, start_profile_time_s=500.0,
                          start_chamber_time_s=1000.0)
    res = b._on_pause(None, Trigger.Response())
    assert res.success and res.message.startswith('pauses at the first sample')
    assert play(b, [1100, 1110]) == [6.0, 6.0] and b.gap is None     # no resume gap
    b.destroy_node()
    # the chamber clock restarted (a device reboot) while it was paused: still paused at 600 s
    c = player_with_state(ctx, ramp, state)
    assert play(c, [2]) == [6.0] and c.playback.mode.value == 'paused'
    c._on_resume(None, Trigger.Response())
    assert play(c, [12, 22]) == [6.1, 6.2]
    c.destroy_node()
    # playing, and the clock restarted: placed by UTC time since the snapshot (40 s)
    wall = json.loads(state.read_text())['wall_time_s']
    monkeypatch.setattr(reference_player, 'time', types.SimpleNamespace(
        time=lambda: wall + 40.0, monotonic=reference_player.time.monotonic))
    d = player_with_state(ctx, ramp, state)
    assert play(d, [5]) == [6.5] and d._start_pub.values == [pytest.approx(5 - 650.0)]
    d.destroy_node()
    monkeypatch.undo()
    # load_profile before the first sample: the new trace from its start, not the old clock
    e = player_with_state(ctx, ramp, state)
    rise = tmp_path / 'rise.csv'
    rise.write_text('time_s,temperature_c\n0,20\n100,30\n')
    assert e._on_load(LoadProfile.Request(path=str(rise), start_now=True),
                      LoadProfile.Response()).success
    assert play(e, [3000, 3010]) == [20.0, 21.0]
    e.destroy_node()


def test_a_state_file_of_another_trial_or_torn_starts_afresh(ctx, tmp_path):
    ramp, other = tmp_path / 'ramp.csv', tmp_path / 'other.csv'
    ramp.write_text(RAMP)
    other.write_text('time_s,temperature_c\n0,5\n1000,6\n')
    state = tmp_path / 'player.state.json'
    a = player_with_state(ctx, other, state)
    play(a, [0, 500])
    a.destroy_node()
    b = player_with_state(ctx, ramp, state)            # a leftover file of another trial
    assert b._notice[0].startswith(f'state file {state}: of a trial of another profile (this '
                                   f'node plays {ramp}): the profile starts afresh')
    assert play(b, [600, 610]) == [0.0, 0.1]
    b.destroy_node()
    snap = json.loads(state.read_text())
    for bad, why in ((dict(snap, mode='paused', hold_c=None), 'hold_c = None'),
                     (dict(snap, profile_time_s=-1.0), 'profile_time_s = -1.0'),
                     (dict(snap, chamber_time_s='600'), "chamber_time_s = '600'"),
                     ({k: v for k, v in snap.items() if k != 'configured_sha256'},
                      "'configured_sha256'")):
        state.write_text(json.dumps(bad))
        c = player_with_state(ctx, ramp, state)
        assert c._notice[0].startswith(f'state file {state}: unreadable (') and why in \
            c._notice[0], c._notice[0]
        assert play(c, [700, 710]) == [0.0, 0.1]
        c.destroy_node()


def test_pre_conditioning_does_not_wait_for_the_air_of_a_sample_before_a_gap(ctx, tmp_path):
    # pre-conditioning judges sample k - 1's air when it publishes sample k, and waits for that
    # air when it is late; a clock that jumps ahead (plant_sim restarted 7 samples on) means
    # the air before the gap never comes: the reference of the new sample is published at once
    # (it waited, and the loops, missing it, stalled for their stall_timeout_s)
    from test.nodes.graph_helpers import write_profile
    prof = write_profile(tmp_path / 'p.csv', [(0, 4.0), (3600, 4.0)])
    node = make_player(ctx, prof, precondition=True, infeasible_ahead_s=0.0)
    node._pub = References()
    node._start_pub = Recorder()
    try:
        for t in range(5):
            node._on_clock(Clock(clock=Time(sec=t)))
            node._air_of(t * 10**9, 9.0)
        node._on_clock(Clock(clock=Time(sec=5)))       # its air never comes: the plant died
        assert len(node._pub.values) == 6
        node._on_clock(Clock(clock=Time(sec=6)))       # one sample on: wait for air(5)
        assert len(node._pub.values) == 6
        node._on_clock(Clock(clock=Time(sec=13)))      # the restarted plant, 7 samples on
        assert len(node._pub.values) == 8 and node._pub.values[-1] == 4.0
        assert node.playback.mode.value == 'precondition'   # still settling, not started
    finally:
        node.destroy_node()
