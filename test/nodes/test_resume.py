"""Resume of an interrupted simulated trial (``peltier-chamber run --resume``): a trial killed
with SIGKILL mid-way is continued in its folder; parts, sample continuity, plant state and
metrics are checked; every refusal leaves the folder unchanged."""
import hashlib
import json
import math
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from peltier_chamber.core.engine import TrialConfig, simulate
from peltier_chamber.core.profiles import load_profile
from peltier_chamber.nodes.resume import ResumeError, plan_resume
from test.nodes.graph_helpers import REPO, isolated_env, start, wait_for, write_profile
from test.metric_checks import assert_streamed_metrics

HOURS = 3


def folder_digest(folder):
    """Every file's path, size and SHA-256 (a refused resume must not change any)."""
    out = {}
    for f in sorted(folder.rglob('*')):
        if f.is_file():
            out[str(f.relative_to(folder))] = hashlib.sha256(f.read_bytes()).hexdigest()
    return out


def kill_when(p, ready, what: str, timeout_s: float = 120.0) -> None:
    """SIGKILL the trial process ``p`` once ``ready()`` holds (it must still run then); a
    process still there when this ends is killed and reaped."""
    try:
        wait_for(lambda: ready() or p.poll() is not None, timeout_s, what=what)
        assert p.poll() is None, p.communicate()[1][-2000:]
        p.send_signal(signal.SIGKILL)
        p.wait(10)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


@pytest.fixture(scope='module')
def killed(tmp_path_factory):
    """A 3-h trial on the physical plant, SIGKILLed once its complete parts (at least three)
    hold 4,000 samples: in the hold (601-9000 s), at 2000x with 1-s parts about sample
    4,000-6,000 on any machine."""
    tmp = tmp_path_factory.mktemp('resume')
    # a step early, a long hold (where the kill lands), a step late (after the resume)
    prof = write_profile(tmp / 'p.csv', [(0, 12), (600, 12), (601, 6), (9000, 6),
                                         (9001, 10), (HOURS * 3600, 10)])
    bag = tmp / 'trial'
    env = isolated_env()
    p = start(['-m', 'peltier_chamber', 'run', '--profile', prof, '--bag', str(bag),
               '--no-precondition', '--flush-interval-s', '1', '--real-time-factor', '2000'],
              env)
    # killed by a sample count, not by parts alone: a part holds 1 s of wall time, so three of
    # them are 2,000-6,000 samples by the machine's speed, and before 2,000 the resume would
    # land in the first step's transient, not in the hold
    kill_when(p, lambda: len(list(bag.glob('part_*/metadata.yaml'))) >= 3
              and recorded_air_samples(bag) >= 4000, 'three complete parts, 4,000 samples')
    # the one-process-per-node mode is not used: its children die with the parent
    return tmp, prof, bag


def recorded_air_samples(bag) -> int:
    """Air samples in the bag's closed parts (their metadata.yaml): what a hard kill keeps."""
    from rosbags.rosbag2 import Reader, ReaderError
    n = 0
    for part in sorted(p.parent for p in bag.glob('part_*/metadata.yaml')):
        try:
            with Reader(part) as r:
                n += sum(c.msgcount for c in r.connections
                         if c.topic == '/chamber/air_temperature')
        except ReaderError:        # its metadata.yaml is being written: counts once it is
            pass
    return n


def stamps_and_values(bag, name, parts=None):
    """Stamps and values of a Temperature topic over the complete parts (or ``parts``)."""
    from rosbags.highlevel import AnyReader
    from peltier_chamber.recording.bag import complete_parts, make_typestore
    t, v = [], []
    paths = [bag / p for p in parts] if parts is not None else complete_parts(bag)
    with AnyReader(paths, default_typestore=make_typestore()) as reader:
        conns = [c for c in reader.connections if c.topic == f'/chamber/{name}']
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            t.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
            v.append(msg.temperature)
    return np.array(t), np.array(v)


def joined(bag, name, plan, new_parts):
    t0, v0 = stamps_and_values(bag, name, plan.complete_parts)
    t1, v1 = stamps_and_values(bag, name, new_parts)
    keep = t0 < plan.first_sample
    t = np.concatenate([t0[keep], t1])
    v = np.concatenate([v0[keep], v1])
    order = np.argsort(t, kind='stable')
    return t[order], v[order]


def test_a_killed_trial_resumes_in_its_folder(killed, tmp_path):
    tmp, prof, src = killed
    bag = tmp_path / 'trial'
    shutil.copytree(src, bag)
    before = folder_digest(bag)
    old_parts = sorted(p.name for p in bag.glob('part_*'))
    plan = plan_resume(bag)
    n = HOURS * 3600 + 1
    assert 0 < plan.first_sample < n
    assert plan.next_part == len(old_parts)
    assert plan.profile_time_s == pytest.approx(plan.first_sample * 1.0)
    # the plant rebuilt on every recorded duty agrees with plant_sim's own reports (6 digits)
    assert plan.state_source == 'replay' and plan.state_deviation_c <= 0.002
    assert plan.missing_duties == 0 and plan.state_sample < plan.first_sample
    env = isolated_env()
    out = subprocess.run([sys.executable, '-m', 'peltier_chamber', 'run', '--resume', str(bag),
                          '--json', '--flush-interval-s', '2'], env=env, cwd=REPO,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert f'resuming at sample {plan.first_sample}' in out.stderr       # the header, first
    progress = [ln for ln in out.stderr.splitlines() if ln.startswith('run: ') and '%' in ln]
    assert progress and progress[-1].startswith('run: 100.0 %')  # a line per 10 % off a tty
    assert out.stderr.index('resuming at') < out.stderr.index(progress[0])
    metrics = json.loads(out.stdout)
    # the progress line's MAE is the whole trial's, as the final metrics (not the resumed
    # part's alone): 4 decimals printed
    assert float(progress[-1].split('MAE ')[1].split()[0]) == pytest.approx(metrics['mae'],
                                                                          abs=6e-5)
    # the old parts are untouched, the new ones come after them
    after = folder_digest(bag)
    for name, digest in before.items():
        # trial.json and alarms.jsonl carry on (every start, every alarm); a trial.json.tmp is
        # the kill landing between the sidecar's write and its rename: the resume removes it
        if name not in ('trial.json', 'alarms.jsonl') and not name.endswith('.tmp'):
            assert after[name] == digest, name
    new_parts = sorted(p.name for p in bag.glob('part_*') if p.name not in old_parts)
    assert new_parts and new_parts[0] == f'part_{len(old_parts):04d}'
    assert all((bag / p / 'metadata.yaml').is_file() for p in new_parts)
    info = json.loads((bag / 'trial.json').read_text())
    # run's trial.json says what it ran: recorded into its folder, with the alarm node
    assert Path(info['bag']).name == src.name and info['alarms'] is True
    assert [s['kind'] for s in info['starts']] == ['start', 'resume']
    assert info['starts'][1]['first_sample'] == plan.first_sample
    assert info['starts'][1]['first_part'] == new_parts[0]
    # every sample 0 .. n-1 in the complete parts, no gap; a sample recorded before the kill
    # whose duty was lost (at most the last one or two) is there twice: the original's, then
    # the resumed run's (trial.json's first_sample says which is which)
    k = plan.first_sample
    t, air = stamps_and_values(bag, 'air_temperature')
    tr, ref = stamps_and_values(bag, 'reference')
    for stamps in (t, tr):
        assert np.array_equal(np.unique(stamps), np.arange(n, dtype=float))
        values, counts = np.unique(stamps, return_counts=True)
        dup = values[counts > 1]
        assert counts.max() <= 2 and np.all((dup >= k) & (dup < k + 3)), dup
    # the trial as it stands: the original's samples before k, the resumed run's from k
    t, air = joined(bag, 'air_temperature', plan, new_parts)
    tr, ref = joined(bag, 'reference', plan, new_parts)
    # the reference continues at the recorded profile time: equal to the uninterrupted trial
    eng = simulate(TrialConfig(load_profile(prof)))
    np.testing.assert_allclose(ref, eng.reference_c, atol=1e-12)
    # before the resume the samples are the uninterrupted trial's own (the graph equals the
    # engine); after it the plant starts from the replayed state: its first 10 min stay within
    # noise + the hidden-state error of the uninterrupted trial
    np.testing.assert_allclose(air[:k], eng.air_measured_c[:k], atol=1e-9)
    # the plant restarts in the uninterrupted trial's true state at k (hidden states too)
    assert plan.air_c == pytest.approx(eng.air_true_c[k], abs=1e-9)
    after10 = np.abs(air[k:k + 600] - eng.air_measured_c[k:k + 600])
    print(f'resume at sample {k} (plant replayed, {plan.state_deviation_c:.2g} degC from the '
          f'reports): first 10 min |air - uninterrupted| mean {np.mean(after10):.4f}, max '
          f'{after10.max():.4f} degC; MAE {metrics["mae"]:.5f} vs {eng.metrics["mae"]:.5f}')
    # the loops restart from rest (zero integrators, zero duty): a transient on top of two
    # independent noise sequences (sigma 0.033 degC each: mean |diff| about 0.04 alone).
    # Measured: mean 0.08-0.17, max 0.26-0.41 degC in the first 10 min; 0.07-0.18 degC mean
    # 30-40 min on (docs/unattended.md)
    assert np.mean(after10) < 0.3 and np.max(after10) < 0.6, (np.mean(after10), after10.max())
    if k + 2400 < 9000:
        later = np.abs(air[k + 1800:k + 2400] - eng.air_measured_c[k + 1800:k + 2400])
        assert np.mean(later) < 0.3, np.mean(later)
    # the whole-trial metrics: every sample, close to the uninterrupted trial's
    assert metrics['samples'] == n and metrics['invalid_samples'] == 0
    assert metrics['mae'] == pytest.approx(eng.metrics['mae'], rel=0.08)
    assert metrics['rmse'] == pytest.approx(eng.metrics['rmse'], rel=0.08)
    from peltier_chamber.core.metrics import trial_metrics
    exact = trial_metrics(air, ref)
    assert_streamed_metrics(metrics, exact)


def test_a_resumed_trial_killed_again_resumes_again_and_reports_whole(killed, tmp_path):
    """SIGKILL, resume, SIGKILL again once the resume closed a part of its own: the first
    kill's unclosed part is no longer the last, and the second resume takes it as the part an
    earlier resume continued after (trial.json's starts list it), instead of refusing a
    "damaged part"; run to the end, the report finds the trial whole (none of its samples is
    missing: they were simulated again)."""
    _, _, src = killed
    bag = tmp_path / 'trial'
    shutil.copytree(src, bag)
    first = plan_resume(bag)
    if not first.unclosed_parts:
        # the fixture's kill landed between two parts: leave what a kill inside a part leaves
        # (its directory and an empty file, no metadata.yaml)
        part = bag / f'part_{first.next_part:04d}'
        part.mkdir()
        (part / f'{part.name}.mcap').write_bytes(b'')
        first = plan_resume(bag)
    assert len(first.unclosed_parts) == 1
    old = {p.name for p in bag.glob('part_*')}
    p = start(['-m', 'peltier_chamber', 'run', '--resume', str(bag), '--flush-interval-s', '1',
               '--real-time-factor', '2000'], isolated_env())
    kill_when(p, lambda: any((q / 'metadata.yaml').is_file() for q in bag.glob('part_*')
                             if q.name not in old), 'a part of the resume closed')
    second = plan_resume(bag)
    assert first.unclosed_parts[0] in second.unclosed_parts
    assert second.first_sample > first.first_sample
    out = subprocess.run([sys.executable, '-m', 'peltier_chamber', 'run', '--resume', str(bag),
                          '--flush-interval-s', '2'], env=isolated_env(), cwd=REPO,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    from peltier_chamber.report import write_report
    m = write_report(bag, tmp_path / 'report', csv=False)
    assert not m['partial'], m['partial_reasons']
    assert m['samples'] == HOURS * 3600 + 1
    # the report tells the two resumes, where each continued
    assert [r['first_sample'] for r in m['resumes']] == [first.first_sample,
                                                         second.first_sample]
    page = (tmp_path / 'report' / 'index.html').read_text()
    assert f'Resumed at sample {first.first_sample:,} (' in page


def refused(bag, match, **kw):
    before = folder_digest(bag)
    with pytest.raises(ResumeError, match=match):
        plan_resume(bag, **kw)
    assert folder_digest(bag) == before


def test_refusals_name_the_file_and_change_nothing(killed, tmp_path):
    tmp, prof, src = killed
    refused(tmp_path / 'nothing', 'no such directory')
    (tmp_path / 'a_file').write_text('x')
    refused(tmp_path / 'a_file', r'not a trial folder \(a file, not a directory: give the '
            'folder that holds trial.json')
    (tmp_path / 'empty').mkdir()
    refused(tmp_path / 'empty', r'not a trial folder \(no trial.json\)')
    # a newer trial.json
    newer = tmp_path / 'newer'
    shutil.copytree(src, newer)
    info = json.loads((newer / 'trial.json').read_text())
    info['trial_json_version'] = 99
    (newer / 'trial.json').write_text(json.dumps(info))
    refused(newer, r'trial.json: trial_json_version 99 is newer')
    # a different controller set, plant or profile
    for kw, what in (({'controller_set': 'baseline-zn'}, '--controller'),
                     ({'plant': 'fopdt'}, '--plant'),
                     ({'profile': str(REPO / 'config/profiles/cold_chain_24h.csv')},
                      '--profile')):
        refused(src, f'{what} .* differs from the trial', **kw)
    # the profile file edited since the start
    edited = tmp_path / 'edited'
    shutil.copytree(src, edited)
    info = json.loads((edited / 'trial.json').read_text())
    prof2 = tmp_path / 'p2.csv'
    prof2.write_text((tmp / 'p.csv').read_text() + '10801,17\n')
    info['profile'] = str(prof2)
    (edited / 'trial.json').write_text(json.dumps(info))
    refused(edited, 'p2.csv: the profile file changed')
    # a part without metadata that is not the last one
    holed = tmp_path / 'holed'
    shutil.copytree(src, holed)
    (holed / 'part_0001' / 'metadata.yaml').unlink()
    refused(holed, r'part_0001: no metadata.yaml, and it is not the last part')
    # a truncated MCAP in a complete part
    cut = tmp_path / 'cut'
    shutil.copytree(src, cut)
    mcap = next((cut / 'part_0001').glob('*.mcap'))
    data = mcap.read_bytes()
    mcap.write_bytes(data[:len(data) // 2])
    refused(cut, r'part_0001: damaged part')
    # a finished trial
    done = tmp_path / 'done'
    done.mkdir()
    shutil.copy(src / 'trial.json', done / 'trial.json')
    info = json.loads((done / 'trial.json').read_text())
    info['duration_s'] = 100.0                 # shorter than what the parts already hold
    (done / 'trial.json').write_text(json.dumps(info))
    shutil.copytree(src / 'part_0000', done / 'part_0000')
    refused(done, 'nothing to resume: the trial is complete')


def player_diagnostics_recorded(bag) -> bool:
    """A closed part holds a status of the reference player (its mode is what a resume reads)."""
    from peltier_chamber.recording.bag import RecordingError, complete_parts, read_messages
    try:
        parts = complete_parts(bag)
    except RecordingError:                   # no part closed yet
        return False
    for part in parts:
        try:
            for _, _, msg in read_messages(part, topics=['/diagnostics']):
                if any(st.name.endswith('/reference_player') for st in msg.status):
                    return True
        except Exception:  # noqa: BLE001 - its metadata.yaml is being written: next time
            return False
    return False


def test_a_trial_killed_while_pre_conditioning_pre_conditions_again_on_resume(tmp_path):
    """run --precondition, killed before the chamber settled on the first reference (at 20x
    real time the settling takes at least 10 min of chamber time, 30 s of wall time; the kill
    comes once a closed part holds the player's diagnostics, about 2 s): the profile never
    started, so the resume pre-conditions again from the chamber's state (it was refused:
    "start it again") and then plays the whole profile; the whole-trial metrics are the
    profile's, the pre-conditioning (both attempts) counted apart, as in the report."""
    prof = write_profile(tmp_path / 'p.csv', [(0, 4.0), (3600, 4.0), (7200, 8.0)])
    bag = tmp_path / 'trial'
    p = start(['-m', 'peltier_chamber', 'run', '--profile', prof, '--bag', str(bag),
               '--precondition', '--flush-interval-s', '1', '--real-time-factor', '20'],
              isolated_env())
    kill_when(p, lambda: player_diagnostics_recorded(bag),
              "a closed part with the player's diagnostics")
    # its report has no profile to score: refused in one line
    from peltier_chamber.core.errors import DataError
    from peltier_chamber.report import write_report
    with pytest.raises(DataError, match='its profile never started'):
        write_report(bag, tmp_path / 'early', csv=False)
    assert not (tmp_path / 'early').exists()       # and it leaves no empty directory
    with pytest.raises(DataError, match='its profile never started'):
        write_report(bag, tmp_path / 'early')       # with series.csv's rows: the same
    assert not (tmp_path / 'early').exists()
    plan = plan_resume(bag)
    assert plan.preconditioning and plan.samples_left == 7201
    assert plan.first_sample > 0 and plan.precondition_samples == plan.first_sample
    # the same folder as a hardware trial's (it was refused: "start it again"): the device is
    # the plant, nothing is replayed, and the player starts afresh (pre-conditioning again)
    hw = tmp_path / 'hardware'
    shutil.copytree(bag, hw)
    info = json.loads((hw / 'trial.json').read_text())
    (hw / 'trial.json').write_text(json.dumps({**info, 'plant': 'hardware',
                                               'port': '/dev/ttyUSB0'}))
    hp = plan_resume(hw)
    assert hp.hardware and hp.preconditioning and hp.samples_left == 7201
    assert hp.first_sample == plan.first_sample and hp.state_source == 'device'
    assert hp.precondition_samples == plan.precondition_samples
    start_params = hp.node_parameters()['reference_player']
    assert math.isnan(start_params['start_profile_time_s'])
    assert start_params['start_chamber_time_s'] == plan.first_sample - 1
    out = subprocess.run([sys.executable, '-m', 'peltier_chamber', 'run', '--resume',
                          str(bag), '--json', '--flush-interval-s', '2'], env=isolated_env(),
                         cwd=REPO, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert 'pre-conditioning again: the profile had not started' in out.stderr
    metrics = json.loads(out.stdout)
    assert metrics['samples'] == 7201
    pc = metrics['precondition']
    assert pc['duration_s'] > plan.t_s + 600.0      # settled for 10 min after the resume
    assert pc['samples'] == int(round(pc['duration_s']))      # samples 0 .. start - 1
    info = json.loads((bag / 'trial.json').read_text())
    assert info['starts'][-1]['profile_time_s'] is None       # JSON, not NaN
    m = write_report(bag, tmp_path / 'report', csv=False)
    assert m['samples'] == 7201 and m['mae'] == pytest.approx(metrics['mae'], abs=1e-9)
    assert m['precondition']['duration_s'] == pytest.approx(pc['duration_s'])


@pytest.mark.parametrize('option, line', [
    (['--controller', 'baseline-zn'], "--controller 'baseline-zn' differs from the trial's"),
    (['--ambient', '25'], "--ambient 25.0 differs from the trial's 20.0"),
    (['--seed', '3'], "--seed 3 differs from the trial's 0"),
    (['--no-preview'], "--no-preview False differs from the trial's True"),
    (['--duration-h', '30'], "--duration-h 30.0 differs from the trial's 3.0"),   # in hours
], ids=['controller', 'ambient', 'seed', 'preview', 'duration'])
def test_run_resume_refusal_is_one_line_with_status_2(killed, tmp_path, option, line):
    """A resume continues the trial as it was made: an option that would change it is refused
    (the ambient and the seed were taken and silently ignored), one line, exit 2."""
    _, _, src = killed
    before = folder_digest(src)
    out = subprocess.run([sys.executable, '-m', 'peltier_chamber', 'run', '--resume',
                          str(src), *option], env=isolated_env(), cwd=REPO,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    assert 'Traceback' not in out.stderr
    assert line in out.stderr.strip().splitlines()[-1]
    assert folder_digest(src) == before


@pytest.mark.parametrize('mode', [[], ['--processes']], ids=['one-process', 'processes'])
def test_chamber_bringup_resumes_the_same_folder(killed, tmp_path, mode):
    """``chamber_bringup --resume`` (in one process, and one process per node): the same plan
    as ``run --resume`` (plant state, profile clock, parts appended), the trial played to its
    end, every sample present once."""
    _, prof, original = killed
    bag = tmp_path / 'trial'
    shutil.copytree(original, bag)
    from peltier_chamber.nodes.resume import plan_resume
    plan = plan_resume(bag)
    old_parts = {p.name for p in bag.glob('part_*')}
    p = start(['-m', 'peltier_chamber.nodes.bringup_main', '--resume', str(bag),
               '--log-level', 'warn', '--real-time-factor', '2000', *mode],
              isolated_env())
    _, err = p.communicate(timeout=240)
    assert p.returncode == 0, err[:3000] + '\n...\n' + err[-2000:]
    assert 'every trial is complete' in err and 'Traceback' not in err
    new_parts = sorted(q.name for q in bag.glob('part_*') if q.name not in old_parts)
    assert new_parts and new_parts[0] == f'part_{plan.next_part:04d}'
    t, _ = joined(bag, 'air_temperature', plan, new_parts)
    assert np.array_equal(t, np.arange(HOURS * 3600 + 1.0))     # every sample, once
    _, ref = joined(bag, 'reference', plan, new_parts)           # the profile clock continued
    np.testing.assert_allclose(ref, simulate(TrialConfig(load_profile(prof))).reference_c,
                               atol=1e-12)
    info = json.loads((bag / 'trial.json').read_text())
    assert [s['kind'] for s in info['starts']] == ['start', 'resume']
    assert info['starts'][1]['first_sample'] == plan.first_sample


TOPICS_COMPARED = ('reference', 'air_temperature', 'cell_temperature', 'cell_reference')


def test_a_resume_with_one_process_per_node_continues_exactly_as_in_one_process(killed,
                                                                                  tmp_path):
    """``run --resume DIR --processes``: plant_sim (state_file: sample k_r and the replayed
    plant) and reference_player (start_profile_time_s at k_r dt) get the start state as
    parameters, the same path as in one process, so the resumed samples are the in-process
    resume's own."""
    _, prof, src = killed
    got = {}
    for i, (mode, extra) in enumerate((('one', []), ('procs', ['--processes']))):
        bag = tmp_path / mode
        shutil.copytree(src, bag)
        plan = plan_resume(bag)
        old = {p.name for p in bag.glob('part_*')}
        out = subprocess.run([sys.executable, '-m', 'peltier_chamber', 'run', '--resume',
                              str(bag), '--json', '--flush-interval-s', '2', *extra],
                             env=isolated_env(), cwd=REPO, capture_output=True,
                             text=True, timeout=600)
        assert out.returncode == 0, out.stderr[-3000:]
        new = sorted(p.name for p in bag.glob('part_*') if p.name not in old)
        assert new and new[0] == f'part_{plan.next_part:04d}'
        got[mode] = ({n: stamps_and_values(bag, n, new) for n in TOPICS_COMPARED},
                     json.loads(out.stdout), plan)
        info = json.loads((bag / 'trial.json').read_text())
        assert [s['kind'] for s in info['starts']] == ['start', 'resume']
    (one, m_one, plan), (procs, m_procs, _) = got['one'], got['procs']
    k, n = plan.first_sample, HOURS * 3600 + 1
    for name in TOPICS_COMPARED:
        t1, v1 = one[name]
        t2, v2 = procs[name]
        assert np.array_equal(t1, np.arange(k, n, dtype=float)), name   # from k_r, each once
        assert np.array_equal(t1, t2), name
        np.testing.assert_allclose(v2, v1, rtol=0, atol=1e-9, err_msg=name)
    # the profile clock: the reference of the resumed samples is the uninterrupted trial's
    eng = simulate(TrialConfig(load_profile(prof)))
    np.testing.assert_allclose(procs['reference'][1], eng.reference_c[k:], atol=1e-12)
    for key in ('mae', 'rmse', 'bias', 'samples'):
        assert m_procs[key] == pytest.approx(m_one[key], rel=1e-9, abs=1e-12), key
    print(f'resume at sample {k}: {n - k} samples resumed, one process per node = one '
          f'process to {max(np.max(np.abs(procs[x][1] - one[x][1])) for x in TOPICS_COMPARED):.1e}'
          f' degC; MAE {m_procs["mae"]:.6f} / {m_one["mae"]:.6f}')


# --- hardware: the virtual ESP32 in lockstep ---------------------------------------------------
DOWN_MS = 60_000            # device time that passes while the host is down


def test_a_hardware_trial_resumes_at_the_wall_clock_position(tmp_path, ros_env):
    """chamber_bringup --plant hardware against the virtual ESP32 (lockstep: device time moves
    only by this test's steps), SIGKILLed mid-trial; the device's watchdog holds zero duty
    while 60 s of device time pass; chamber_bringup --resume: the profile clock continues at
    its planned position (profile time at the last recorded sample + the chamber time since:
    the trace did not pause), the gap is in trial.json and on /diagnostics, the loops restart
    from zero duty, and the report states the gap and keeps it out of the metrics."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Temperature
    from std_msgs.msg import Float64
    from peltier_chamber.nodes.topics import DATA_QOS, from_stamp
    from peltier_chamber.report import write_report
    from test.link.virtual_device import VirtualDevice
    link = tmp_path / 'ttyESP32'
    dev = VirtualDevice('--period-ms', '100', '--link', str(link), '--air0', '14',
                        lockstep=True)
    prof = write_profile(tmp_path / 'p.csv', [(0, 14.0), (7200, 16.0)])   # a ramp
    params = tmp_path / 'params.yaml'
    # parts closed every second of wall time; the watchdog outlasts a 1-s lockstep step
    params.write_text('/**/recorder:\n  ros__parameters:\n    flush_interval_s: 1.0\n'
                      '/**/hardware_interface:\n  ros__parameters:\n    watchdog_ms: 2000\n')
    bag = tmp_path / 'trial'
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    tool = rclpy.create_node('hw_resume_tool', context=ctx)
    ex.add_node(tool)
    air, duty, ref = [], [], {}
    tool.create_subscription(Temperature, '/chamber/air_temperature', lambda m: air.append(
        from_stamp(m.header.stamp)), DATA_QOS)
    tool.create_subscription(Float64, '/chamber/duty', lambda m: duty.append(m.data), DATA_QOS)
    tool.create_subscription(Temperature, '/chamber/reference', lambda m: ref.__setitem__(
        from_stamp(m.header.stamp), m.temperature), DATA_QOS)

    def spin():
        ex.spin_once(timeout_sec=0.005)

    def first_sample(host):
        """Step 100 ms at a time until the (re)started host publishes a sample."""
        n = len(air)
        for _ in range(600):
            assert host.poll() is None, host.communicate()[1][-3000:]
            dev.step(100, 0, spin=spin)
            deadline = time.monotonic() + 1.0
            while len(air) == n and time.monotonic() < deadline:
                spin()
            if len(air) > n:
                return
        raise AssertionError('the host never published a sample')

    def sample():
        """One 1-s step of device time; returns once its sample and duty were seen."""
        n_air, n_duty = len(air), len(duty)
        dev.step(1000, 0, spin=spin)
        wait_for(lambda: len(air) > n_air and len(duty) > n_duty, 60, spin,
                 f'the sample of {dev.t_ms} ms and its duty')

    cmd = ['-m', 'peltier_chamber.nodes.bringup_main', '--log-level', 'warn']
    host = start(cmd + ['--plant', 'hardware', '--port', str(link), '--profile', prof,
                        '--no-precondition', '--bag', str(bag), '--params-file',
                        str(params)], ros_env)
    resumed = None
    try:
        first_sample(host)
        # parts close on wall time (1 s here): a slow start can close several before the
        # first samples, so go on until closed parts hold 60 samples (the kill then lands in
        # a later part)
        while len(air) < 60 or recorded_air_samples(bag) < 60:
            sample()
        t_seen = air[-1]                         # the last sample before the host died
        host.send_signal(signal.SIGKILL)
        host.wait(10)
        dev.send('unplug')                       # the host's port is gone
        dev.step(DOWN_MS, 0)
        st = dev.status()
        assert st['duty'] == 0.0 and st['faults'] & 1      # the watchdog holds zero duty
        dev.send('plug')
        plan = plan_resume(bag)
        assert plan.hardware and plan.chamber_time_s <= t_seen
        offset = plan.chamber_time_s - plan.profile_time_s   # profile time 0 on the clock
        old_parts = {p.name for p in bag.glob('part_*')}
        n_old = len(air)
        resumed = start(cmd + ['--resume', str(bag)], ros_env)
        first_sample(resumed)
        t1 = air[n_old]
        for _ in range(30):
            sample()
        resumed.send_signal(signal.SIGINT)
        _, err = resumed.communicate(timeout=60)
        assert resumed.returncode == 0, err[-3000:]
        assert 'resumed after a gap' in err
    finally:
        for p in (host, resumed):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
        tool.destroy_node()
        rclpy.try_shutdown(context=ctx)
        dev.close()
    # the gap: from the last whole recorded sample to the first new one, at least the time the
    # host was down on the chamber's clock, in trial.json
    assert t1 - t_seen >= DOWN_MS / 1000
    # the first sample the resumed chamber recorded (this test's reader can match the new
    # publishers a sample or two late on a loaded machine: it saw t1 >= that)
    new_parts = sorted(p.name for p in bag.glob('part_*') if p.name not in old_parts)
    tr, vr = stamps_and_values(bag, 'reference', new_parts)
    assert tr[0] <= t1
    t1 = float(tr[0])
    info = json.loads((bag / 'trial.json').read_text())
    assert [s['kind'] for s in info['starts']] == ['start', 'resume']
    gap = info['starts'][1]['gap']
    length = t1 - plan.chamber_time_s
    assert gap['start_s'] == plan.chamber_time_s and gap['end_s'] == t1
    assert gap['length_s'] == pytest.approx(length, abs=1e-9)
    assert gap['missing_samples'] == round(length) - 1
    assert gap['profile_end_s'] == pytest.approx(plan.profile_time_s + length, abs=1e-9)
    assert not gap['clock_restarted']
    # the profile clock did not pause: every reference, before and after the gap, is the
    # profile at (chamber time - the trial's one offset)
    profile = load_profile(prof)
    t_ref = np.array(sorted(ref))
    want = np.array([float(profile.at(min(t - offset, profile.duration_s))) for t in t_ref])
    np.testing.assert_allclose([ref[t] for t in t_ref], want, atol=1e-9)
    assert vr[0] == pytest.approx(float(profile.at(plan.profile_time_s + length)), abs=1e-12)
    # the loops restart from zero duty (no step back to the old command), read from the bag:
    # this test's own reader can still hold a duty the killed host sent just before it died
    # and deliver it after the resume
    from peltier_chamber.report import load_series
    series = load_series(bag)
    rows, duties = series['t_s'], series['duty']
    recorded = ~np.isnan(duties)
    duty_before = float(duties[recorded & (rows <= plan.chamber_time_s)][-1])
    after = duties[recorded & (rows >= t1)]
    # a leading copy of the killed host's last duty, bit for bit, is that host's writer still
    # discovered (its lease) and its last sample delivered from FastDDS's shared memory to the
    # new recorder (once in CI, 25 Dec 2026): not a command of the resumed loops
    stale = int(np.argmax(after != duty_before)) if after.size else 0
    assert stale <= 1, after[:5]
    first_duties = after[stale:stale + 3]
    assert first_duties.size == 3
    assert abs(duty_before) > 0.05 and abs(first_duties[0]) < 0.05
    assert all(abs(d) < 0.5 for d in first_duties)
    # the report: a line with the gap; its samples apart; none of it in the metrics
    m = write_report(bag, tmp_path / 'report', jobs=1, csv=False)
    assert m['gaps'] == [gap] and m['gap_missing_samples'] == gap['missing_samples']
    line = next(r for r in m['partial_reasons'] if r.startswith('gap'))
    assert f'{plan.chamber_time_s:.3f} s to {t1:.3f} s, {length:.3f} s' in line
    inside = rows[(rows > plan.chamber_time_s) & (rows < t1)]
    # no sample in the gap (but the one a part cut could leave with air and reference only)
    assert inside.size == 0 or (inside.size == 1 and inside[0] == plan.chamber_time_s + 1.0)
    assert m['samples'] == rows.size
    print(f'hardware resume: last whole sample t = {plan.chamber_time_s:.1f} s (profile '
          f'{plan.profile_time_s:.1f} s), last seen {t_seen:.1f} s, first new {t1:.1f} s: gap '
          f'{length:.1f} s, {gap["missing_samples"]} samples missing; reference at resume '
          f'{vr[0]:.4f} degC = profile at {plan.profile_time_s + length:.1f} s; duty before '
          f'{duty_before:.3f}, first after {first_duties[0]:.4f}; report: {m["samples"]} '
          f'samples, MAE {m["mae"]:.4f} degC')


@pytest.mark.parametrize('first_t_s', [5060.0, 10.0], ids=['device-clock', 'device-rebooted'])
def test_the_player_continues_the_profile_at_the_resume_position(tmp_path, ros_env, first_t_s):
    """reference_player with a hardware resume's start (profile time 100 s at chamber time
    5000 s, that sample 30 s ago by UTC): a first sample at 5060 s plays profile time 160 s and
    reports a 60-s gap; one at 10 s (the device rebooted: its clock restarted) plays profile
    time 100 s + the UTC time since (30 s and the few this test takes)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock as ClockMsg
    from sensor_msgs.msg import Temperature
    from peltier_chamber.nodes.reference_player import ReferencePlayer
    from peltier_chamber.nodes.topics import CLOCK_QOS, DATA_QOS, from_stamp, to_stamp
    prof = write_profile(tmp_path / 'p.csv', [(0, 0.0), (1000, 50.0)])     # 0.05 degC / s
    wall = time.time() - 30.0
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    player = ReferencePlayer(context=ctx, namespace='/resume_player', parameter_overrides=[
        Parameter('use_sim_time', value=True), Parameter('profile', value=prof),
        Parameter('publish_preview', value=False),
        Parameter('start_profile_time_s', value=100.0),
        Parameter('start_chamber_time_s', value=5000.0),
        Parameter('start_wall_time_s', value=wall)])
    tool = rclpy.create_node('tool', context=ctx)
    refs = []
    tool.create_subscription(Temperature, '/resume_player/reference', lambda m: refs.append(
        (from_stamp(m.header.stamp), m.temperature)), DATA_QOS)
    clock = tool.create_publisher(ClockMsg, '/clock', CLOCK_QOS)
    ex.add_node(player)
    ex.add_node(tool)
    try:
        wait_for(lambda: clock.get_subscription_count() > 0 and tool.count_publishers(
            '/resume_player/reference') > 0, 30, lambda: ex.spin_once(timeout_sec=0.01),
            'the player matched')
        clock.publish(ClockMsg(clock=to_stamp(first_t_s)))
        clock.publish(ClockMsg(clock=to_stamp(first_t_s + 1.0)))
        wait_for(lambda: len(refs) == 2, 30, lambda: ex.spin_once(timeout_sec=0.01),
                 'two references')
        done = time.time()
        gap = player.gap
        if first_t_s > 5000:
            assert refs == [(5060.0, 8.0), (5061.0, 8.05)]      # profile 160 s, then 161 s
            assert gap['gap_s'] == 60.0 and gap['gap_missing_samples'] == 59
            assert not gap['gap_clock_restarted']
        else:
            pt = refs[0][1] / 0.05
            assert 130.0 <= pt <= 100.0 + (done - wall) + 1e-6, pt
            assert refs[1][1] == pytest.approx(refs[0][1] + 0.05, abs=1e-9)
            assert gap['gap_clock_restarted'] and gap['gap_s'] >= 30.0
        assert player._diag.level == 'WARN' and 'resumed after a gap' in player._diag.message
        assert float(player._diag.values['gap_end_s']) == first_t_s     # 17 digits
    finally:
        tool.destroy_node()
        player.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_a_trial_json_without_the_preview_field_resumes_with_the_pure_cascade(tmp_path):
    """Trials recorded before the preview was a trial field ran the paper's cascade: their
    resume keeps it (today's default is the preview)."""
    from peltier_chamber.nodes.bringup import ChamberSpec
    from peltier_chamber.nodes.resume import spec_of
    info = ChamberSpec(profile='p.csv').to_json()
    assert info.pop('preview') is True
    assert spec_of(info, tmp_path / 'trial.json').preview is False
    assert spec_of({**info, 'preview': True}, tmp_path / 'trial.json').preview is True


def test_chamber_bringup_refuses_a_resume_that_would_change_the_trial(killed, capsys):
    """chamber_bringup --resume with --ambient / --seed / --no-preview of another value: refused
    in one line with the option (they were taken and silently ignored), nothing in the folder
    changed."""
    from peltier_chamber.nodes import bringup
    _, _, src = killed
    before = folder_digest(src)
    for option, line in ((['--ambient', '25'], "--ambient 25.0 differs from the trial's 20.0"),
                         (['--seed', '3'], "--seed 3 differs from the trial's 0"),
                         (['--no-preview'], "--no-preview False differs from the trial's True")):
        assert bringup.main(['--resume', str(src), *option]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and line in err[0], err
    assert folder_digest(src) == before


def profile_start_recorded(bag) -> bool:
    """A closed part holds the player's profile_start and a later part is closed too (the
    profile has samples in the complete parts)."""
    from peltier_chamber.recording.bag import read_messages
    parts = sorted(p for p in bag.glob('part_*') if (p / 'metadata.yaml').is_file())
    for i, part in enumerate(parts):
        try:
            if any(True for _ in read_messages(part, topics=['/chamber/profile_start'])):
                return len(parts) >= i + 3
        except Exception:  # noqa: BLE001 - its metadata.yaml is being written: next time
            return False
    return False


def test_a_pre_conditioned_trial_killed_in_its_profile_resumes_and_scores_the_profile(
        tmp_path):
    """run --precondition, SIGKILLed once its profile has started: the resume places the
    profile clock at the recorded profile_start (before: refused as complete when the chamber
    samples outnumbered the profile's, or as pre-conditioning), and the whole-trial metrics
    cover the profile part only, the pre-conditioning counted apart: the samples of the
    profile, the pre-conditioning's duration as the uninterrupted trial's (the engine's)."""
    # a long hold where the kill lands (about 600 samples into the profile), a step after
    prof = write_profile(tmp_path / 'p.csv', [(0, 8.0), (3000, 8.0), (3001, 12.0),
                                              (3600, 12.0)])
    bag = tmp_path / 'trial'
    p = start(['-m', 'peltier_chamber', 'run', '--profile', prof, '--bag', str(bag),
               '--precondition', '--flush-interval-s', '1', '--real-time-factor', '300'],
              isolated_env())      # 300x: the 1-h profile takes 12 s, the kill lands in it
    kill_when(p, lambda: profile_start_recorded(bag), 'the profile started in a closed part')
    eng = simulate(TrialConfig(load_profile(prof), precondition=True))
    start_k = int(round(eng.profile_start_s))
    plan = plan_resume(bag)
    assert plan.first_sample > start_k                      # killed in the profile part
    assert plan.profile_time_s == pytest.approx(plan.first_sample - start_k)
    assert plan.precondition_samples == start_k             # samples 0 .. start - 1
    out = subprocess.run([sys.executable, '-m', 'peltier_chamber', 'run', '--resume', str(bag),
                          '--json', '--flush-interval-s', '2'], env=isolated_env(), cwd=REPO,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    metrics = json.loads(out.stdout)
    assert metrics['samples'] == 3601 == eng.metrics['samples']
    assert metrics['precondition'] == {'duration_s': eng.profile_start_s, 'samples': start_k}
    # (the MAE is not the engine's: the loops restart from rest at the resume; it is the
    # MAE of the bag's own profile samples, the report's below)
    progress = [ln for ln in out.stderr.splitlines() if ln.startswith('run: ') and '%' in ln]
    assert progress[-1].startswith('run: 100.0 %  t = 01:00:00')
    # the report of the bag scores the same part, the pre-conditioning apart
    from peltier_chamber.report import write_report
    m = write_report(bag, tmp_path / 'report', csv=False)
    assert m['samples'] == 3601 and not m['partial'], m['partial_reasons']
    assert m['mae'] == pytest.approx(metrics['mae'], abs=1e-9)
    assert m['precondition']['duration_s'] == pytest.approx(eng.profile_start_s)
    assert 'Pre-conditioned for' in (tmp_path / 'report' / 'index.html').read_text()
