"""A node restarted inside a running graph (``docs/resume.md``): a killed ``plant_sim`` restarted
with the same command line continues its clock from its state file (no backward step for the
graph; the loops see a gap and restart bumplessly), and a refused ``load_profile`` is a WARN on
``/diagnostics`` while the trace plays on. Every wait is on a condition (samples seen), never
on wall time; the graphs run in lockstep, as fast as they can."""
import math
import signal
import subprocess
import time

import numpy as np
import pytest

from peltier_chamber.core.chamber_sim import ChamberSim
from peltier_chamber.core.lockstep import (StateJournal, plant_state, read_state_file,
                                           restart_gap_samples, resume_sim)
from test.nodes.graph_helpers import write_profile


# --- the state file, core -------------------------------------------------------------------
@pytest.mark.parametrize('plant', ['physical', 'fopdt'])
def test_the_state_file_rebuilds_the_plant_exactly(tmp_path, plant):
    """Snapshot every 64 samples + the journal of the duties since: a plant_sim killed after
    1,000 samples (the journal never closed) is rebuilt bit for bit, hidden states included,
    then skips 3 samples at zero duty."""
    rng = np.random.default_rng(3)
    sim = ChamberSim(plant, ambient_c=20.0, initial_air_c=12.0, plant_overrides={
        'load_mass_kg': 2.0} if plant == 'physical' else None)
    path = tmp_path / 'plant_sim.state.json'
    journal = StateJournal(path, every=64)
    journal.snapshot(sim, 1000.0)
    for k in range(1000):
        d = float(rng.uniform(-1.0, 1.0))
        sim.apply(d)
        journal.applied(sim, d, 1000.0 + k)
    state = read_state_file(path)             # killed here: nothing closed or flushed
    assert state.kind == 'running' and state.sample == 960 and len(state.duties) == 40
    assert state.wall_time_s == 1999.0
    fresh = ChamberSim(plant, ambient_c=20.0, initial_air_c=12.0, plant_overrides={
        'load_mass_kg': 2.0} if plant == 'physical' else None)
    assert resume_sim(fresh, state, now_wall_s=5000.0) == (1003, 3)
    for _ in range(3):
        sim.apply(0.0)
    assert fresh.k == sim.k and plant_state(fresh.plant) == plant_state(sim.plant)
    # paced trials: the chamber time the wall time down is worth at the trial's pace
    again = ChamberSim(plant, ambient_c=20.0, initial_air_c=12.0, plant_overrides={
        'load_mass_kg': 2.0} if plant == 'physical' else None)
    assert resume_sim(again, state, real_time_factor=100.0,
                      now_wall_s=state.wall_time_s + 12.0) == (1000 + 1200, 1200)
    assert restart_gap_samples(1.0, 0.0, 1e6) == 3
    journal.close()


# --- the graphs -------------------------------------------------------------------------------
rclpy = pytest.importorskip('rclpy')
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.clock import Clock, ClockType  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.task import Future  # noqa: E402
from sensor_msgs.msg import Temperature  # noqa: E402

from peltier_chamber_msgs.msg import LoopState  # noqa: E402
from peltier_chamber_msgs.srv import LoadProfile  # noqa: E402

from peltier_chamber.nodes.bringup import ChamberSpec, InProcessChamber, ProcessChamber  # noqa
from peltier_chamber.nodes.common import make_executor  # noqa: E402
from peltier_chamber.nodes.topics import from_stamp  # noqa: E402

LEVEL = {0: 'OK', 1: 'WARN', 2: 'ERROR', 3: 'STALE'}
# the watcher's own history is deep: a test process that lags behind a loaded machine still
# gets every sample (the writers' reliable pushes land in its DDS history, not Python's)
DEEP = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                  depth=100_000)


class Watcher(Node):
    """Air samples in arrival order, every loop state by stamp, every diagnostic status of the
    chamber; a 20-ms steady heartbeat ends each spin turn."""

    def __init__(self, ns: str, context) -> None:
        super().__init__('restart_watcher', namespace=ns, context=context)
        self.prefix = ns.rstrip('/') + '/'
        self.air = []                       # (stamp, value) in arrival order
        self.refs = {}                      # stamp -> reference
        self.state = {'air_loop': {}, 'face_loop': {}}
        self.diags = []                     # (node, level, message, values)
        self.create_subscription(Temperature, 'air_temperature', lambda m: self.air.append(
            (from_stamp(m.header.stamp), m.temperature)), DEEP)
        self.create_subscription(Temperature, 'reference', lambda m: self.refs.__setitem__(
            from_stamp(m.header.stamp), m.temperature), DEEP)
        for loop in self.state:
            self.create_subscription(LoopState, f'{loop}/state',
                                     lambda m, loop=loop: self.state[loop].__setitem__(
                                         from_stamp(m.header.stamp),
                                         (m.fault, m.output, m.fault_reason)), DEEP)
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 100)
        self.loader = self.create_client(LoadProfile, 'reference_player/load_profile')
        self._wake = []
        self.create_timer(0.02, self._beat, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _beat(self):
        wake, self._wake = self._wake, []
        for f in wake:
            if not f.done():
                f.set_result(True)

    def wake(self):
        f = Future()
        self._wake.append(f)
        return f

    def _on_diag(self, m):
        for st in m.status:
            if st.name.startswith(self.prefix):
                lv = st.level[0] if isinstance(st.level, bytes) else st.level
                self.diags.append((st.name[len(self.prefix):], LEVEL[lv], st.message,
                                   {kv.key: kv.value for kv in st.values}))


def until(ex, watcher, pred, timeout_s, what):
    """Spin until ``pred()`` (the timeout only catches a broken test)."""
    deadline = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < deadline, f'timed out after {timeout_s} s waiting for {what}'
        ex.spin_until_future_complete(watcher.wake(), timeout_sec=0.05)


@pytest.fixture
def graph(ros_env):
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    ex = make_executor(ctx)
    yield ctx, ex
    rclpy.try_shutdown(context=ctx)


PACE = 100.0        # the kill test of test_faults: 100x real time (a watcher keeps up)


def test_a_restarted_plant_continues_its_clock(tmp_path, graph):
    """One process per node, lockstep paced at 100x: plant_sim SIGKILLed mid-trial and
    restarted with its own command line continues from the plant state it had after its last
    applied duty (its state file: snapshot + duty journal), G samples later at zero duty: the
    chamber time its downtime is worth at the trial's pace (at least 3), so /clock never steps
    back; the loops see the gap (after the stale discovery of the killed publisher) and run
    on from zero duty without a step."""
    ctx, ex = graph
    prof = write_profile(tmp_path / 'p.csv', [(0, 12), (600, 12), (601, 8)]
                         + [(h * 3600, 8) for h in range(1, 25)])
    # the profile starts at once (its step at 601 s is what the kill follows)
    spec = ChamberSpec(profile=prof, precondition=False, log_level='warn',
                       namespace='/restart_chamber',
                       clock_topic='/restart_chamber/clock', extra={
        'plant_sim': {'duty_timeout_s': 0.5, 'real_time_factor': PACE},
        'air_loop': {'sync_timeout_s': 0.2}, 'face_loop': {'sync_timeout_s': 0.2}}).resolved()
    chamber = ProcessChamber(spec)
    w = Watcher(spec.namespace, ctx)
    ex.add_node(w)
    try:
        until(ex, w, lambda: len(w.air) >= 700, 120, '700 samples before the kill')
        i = next(i for i, p in enumerate(chamber.procs) if p.args[3] == 'plant_sim')
        old = chamber.procs[i]
        old.send_signal(signal.SIGKILL)
        t_kill = time.monotonic()
        old.wait(10)
        state = read_state_file(chamber.state_dir / 'plant_sim.state.json')
        k_j = state.sample + len(state.duties)   # the plant is at this sample: its last duty was
        n, t_before = len(w.air), max(t for t, _ in w.air)
        assert t_before <= k_j                    # dt 1 s: nothing was published beyond it
        down_at_least = time.monotonic() - t_kill
        chamber.procs[i] = subprocess.Popen(list(old.args))       # the same command line
        until(ex, w, lambda: any(d[0] == 'plant_sim' and 'restarted_at_sample' in d[3]
                                 for d in w.diags), 60, 'the restart on /diagnostics')
        note = next(d for d in w.diags if d[0] == 'plant_sim' and 'restarted_at_sample' in d[3])
        gap = int(note[3]['restart_gap_samples'])
        assert int(note[3]['restarted_at_sample']) == k_j + gap
        until(ex, w, lambda: any(d[0] == 'plant_sim' and d[1] == 'WARN' and 'restarted from'
                                 in d[2] for d in w.diags), 60, 'the restart WARN')
        # the downtime at 100x: at least the wall time between the kill and the new process
        assert gap >= max(3, math.floor(down_at_least * PACE))
        until(ex, w, lambda: len(w.air) >= n + 300, 120, '300 samples after the restart')
        # what the killed process had sent can still come in late: its samples are <= k_j
        late = [t for t, _ in w.air[n:] if t <= k_j]
        n += len(late)
        assert [t for t, _ in w.air[n - len(late):n]] == late    # all before the new ones
        new = [t for t, _ in w.air[n:]]
        # the clock goes on forward from sample k_j + G (plant_sim's own report above; this
        # watcher may match the new publisher a few samples late), then every sample
        assert new[0] >= k_j + gap and all(t > t_before for t in new)
        assert new == list(np.arange(new[0], new[0] + len(new), dtype=float))
        # the plant continued from its state, not from the initial one: the true state the
        # restarted plant_sim reports is the state file's plant (as it was after the last
        # applied duty) run through the gap at zero duty, to the last bit
        sim = ChamberSim('physical', ambient_c=20.0, initial_air_c=12.0)
        resume_sim(sim, state, real_time_factor=PACE, now_wall_s=state.wall_time_s
                   + (gap - 0.5) / PACE)          # the same gap
        assert sim.k == k_j + gap
        assert float(note[3]['restart_air_true_c']) == sim.plant.air_c
        assert float(note[3]['restart_face_true_c']) == sim.plant.face_c
        face = w.state['face_loop']
        # the loops: no backward clock anywhere, the gap re-initialised them from zero duty
        for loop, states in w.state.items():
            assert not any('backwards' in r for _, _, r in states.values()), loop
        # the killed process stays in the others' discovery until its DDS lease ends: until
        # then the loops see two publishers on the clock and hold zero duty (their isolation
        # rule); then they run on from zero duty, without a step
        # (the face loop's, or its stale face reference while the air loop still holds)
        until(ex, w, lambda: sum(1 for t in face if t >= k_j + gap and not face[t][0]) >= 60,
              120, '60 unfaulted face-loop samples after the restart')
        t_ok = min(t for t in face if t >= k_j + gap and not face[t][0])
        held = [t for t in sorted(face) if k_j + gap <= t < t_ok]
        assert all(face[t][1] == 0.0 and ('publishers on' in face[t][2] or 'stale' in
                                          face[t][2] or 'not finite' in face[t][2])
                   for t in held), [face[t] for t in held][-3:]
        after = [face[t] for t in sorted(face) if t >= t_ok][:60]
        assert not any(f for f, _, _ in after), after[:5]
        before = face[max(t for t in face if t < k_j + gap)][1]
        steps = np.abs(np.diff([0.0] + [d for _, d, _ in after]))
        print(f'plant_sim killed with the plant at sample {k_j} (last seen {t_before:.0f}); '
              f'restarted at {k_j + gap} (gap {gap}, down >= {down_at_least:.2f} s); '
              f'{len(held)} samples held at zero duty (the killed '
              f'clock publisher still discovered); duty before {before:.4f}, first after '
              f'{after[0][1]:.4f}, largest step of the first 60 {steps.max():.4f}; air '
              f'{w.air[n - 1][1]:.3f} -> {w.air[n][1]:.3f} degC; true air at the restart '
              f'{sim.plant.air_c:.6f} degC (the state file\'s plant + the gap)')
        # from the zero duty the plant had (no jump back to the old command): the law's own
        # increments (the criterion of test_faults: the first three below 0.5)
        assert abs(after[0][1]) < 0.05 and all(abs(d) < 0.5 for _, d, _ in after[:3])
    finally:
        chamber.stop()
        w.destroy_node()


def test_a_refused_profile_is_a_warning_on_diagnostics(tmp_path, graph):
    """A missing and a malformed file to load_profile: each refused with the reason in the
    response and a WARN from reference_player on /diagnostics naming the file (and line);
    the running trace plays on unchanged."""
    ctx, ex = graph
    prof = write_profile(tmp_path / 'p.csv', [(h * 3600, 10) for h in range(25)])
    spec = ChamberSpec(profile=prof, namespace='/refuse_chamber',
                       clock_topic='/refuse_chamber/clock', extra={
        'plant_sim': {'real_time_factor': 200.0}}).resolved()
    chamber = InProcessChamber(spec, ctx)
    for n in chamber.nodes:
        ex.add_node(n)
    w = Watcher(spec.namespace, ctx)
    ex.add_node(w)
    player = next(n for n in chamber.nodes if n.get_name() == 'reference_player')
    (tmp_path / 'text.csv').write_text('time_s,temperature_c\n0,5\n60,abc\n')
    try:
        until(ex, w, lambda: len(w.refs) >= 20, 60, 'the trial to run')
        until(ex, w, lambda: w.loader.service_is_ready(), 30, 'the load_profile service')
        for name, needle in (('missing.csv', 'missing.csv'), ('text.csv', 'text.csv:3')):
            seen = len(w.diags)
            fut = w.loader.call_async(LoadProfile.Request(path=str(tmp_path / name),
                                                          interpolation='', start_now=True))
            until(ex, w, fut.done, 30, 'the load_profile response')
            res = fut.result()
            assert not res.success and needle in res.message, res.message
            until(ex, w, lambda: any(d[0] == 'reference_player' and d[1] == 'WARN'
                                     and needle in d[2] for d in w.diags[seen:]), 30,
                  f'a WARN naming {needle}')
            warn = next(d for d in w.diags[seen:] if d[0] == 'reference_player'
                        and d[1] == 'WARN' and needle in d[2])
            print(f'/diagnostics WARN: {warn[2]}')
            assert 'load_profile refused' in warn[2]
        t0 = max(w.refs)
        until(ex, w, lambda: max(w.refs) >= t0 + 20, 60, '20 samples after the refusals')
        assert player.playback.profile.source == prof
        assert {v for t, v in w.refs.items()} == {10.0}           # the trace plays on
    finally:
        chamber.destroy()
        w.destroy_node()
