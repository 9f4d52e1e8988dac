"""Operator-proofing (issue 18): every bad input ends in one line naming the option, file or
value, exit status 2, no traceback and nothing half-made; chambers cannot disturb each other;
nothing is accepted silently; chamber_bringup ends when the trial is complete."""
import os
import re
import signal
import subprocess
import sys
import time

import pytest

from peltier_chamber.cli import main as cli_main
from peltier_chamber.core.errors import ConfigError
from peltier_chamber.cli.common import describe_os_error, one_line_errors
from test.nodes.graph_helpers import REPO, spin_until, stop, wait_for, write_profile

rclpy = pytest.importorskip('rclpy')
from rclpy.parameter import Parameter  # noqa: E402

from peltier_chamber.nodes import bringup  # noqa: E402
from peltier_chamber.nodes.common import (load_params_file, node_pattern_matches,  # noqa: E402
                                          params_for)


def one_line(err: str) -> str:
    """stderr of a refused command: exactly one line, no traceback; returns it."""
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert 'Traceback' not in err and 'FATAL' not in err, err
    assert len(lines) == 1, err
    return lines[0]


@pytest.fixture
def context(ros_env):
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


# --- peltier-chamber: one error path -------------------------------------------------------

@pytest.mark.parametrize('hours,line', [
    ('0', 'peltier-chamber profile: error: --duration-h 0: must be > 0 (hours, e.g. 0.5 or 72)'),
    ('-1', 'peltier-chamber profile: error: --duration-h -1: must be > 0 (hours, e.g. 0.5 or 72)'),
    ('0.05', 'peltier-chamber profile: error: --duration-h 0.05: shorter than one logger '
             'interval (--interval-min 5 = 0.0833 h): give at least 0.0833 h or a shorter '
             'interval'),
])
def test_profile_duration_refused_naming_the_option(tmp_path, capsys, hours, line):
    out = tmp_path / 'p.csv'
    assert cli_main(['profile', '--out', str(out), '--duration-h', hours]) == 2
    assert one_line(capsys.readouterr().err) == line
    assert not out.exists()


@pytest.mark.parametrize('hours,samples', [('0.1', 3), ('2', 25), ('2.5', 31)])
def test_profile_short_durations_work(tmp_path, capsys, hours, samples):
    out = tmp_path / 'p.csv'
    assert cli_main(['profile', '--out', str(out), '--duration-h', hours]) == 0
    assert f'({samples} samples, {hours} h)' in capsys.readouterr().out
    from peltier_chamber.core.profiles import load_profile
    assert load_profile(out).duration_s == float(hours) * 3600.0     # a valid profile


def test_os_errors_name_the_path_and_what_to_do(tmp_path, capsys, monkeypatch):
    missing = tmp_path / 'no' / 'p.csv'
    assert cli_main(['profile', '--out', str(missing), '--duration-h', '1']) == 2
    assert one_line(capsys.readouterr().err) == (
        f'peltier-chamber profile: error: {missing}: No such file or directory (check the path)')
    assert cli_main(['profile', '--out', str(tmp_path), '--duration-h', '1']) == 2
    assert one_line(capsys.readouterr().err) == (
        f'peltier-chamber profile: error: {tmp_path}: Is a directory (that is a directory: '
        'name a file)')
    # PermissionError (root writes anywhere here, so the OS is stubbed at the write)
    import pathlib

    def denied(self, *a, **k):
        raise PermissionError(13, 'Permission denied', str(self))
    monkeypatch.setattr(pathlib.Path, 'write_text', denied)
    target = tmp_path / 'ro.csv'
    assert cli_main(['profile', '--out', str(target), '--duration-h', '1']) == 2
    assert one_line(capsys.readouterr().err) == (
        f'peltier-chamber profile: error: {target}: Permission denied (choose a path you may '
        'write, or fix its permissions)')


def test_error_path_ctrl_c_and_bugs(capsys):
    def interrupted():
        raise KeyboardInterrupt
    assert one_line_errors('peltier-chamber x', interrupted) == 130
    assert capsys.readouterr().err == 'peltier-chamber x: interrupted\n'

    def bug():
        raise ZeroDivisionError('a bug keeps its traceback')
    with pytest.raises(ZeroDivisionError):
        one_line_errors('peltier-chamber x', bug)
    e = OSError(28, 'No space left on device', '/data/bag', None, '/data/bag2')
    assert describe_os_error(e) == ('/data/bag -> /data/bag2: No space left on device (the '
                                    'device is full: free space or choose another path)')


def test_report_on_a_missing_path_and_an_unwritable_out_is_one_line(tmp_path, capsys):
    missing = tmp_path / 'nothing-here'
    assert cli_main(['report', str(missing), '--out', str(tmp_path / 'r')]) == 2
    line = one_line(capsys.readouterr().err)
    assert line.startswith('peltier-chamber report: error: ') and str(missing) in line
    assert not (tmp_path / 'r').exists()


# --- params files ----------------------------------------------------------------------------

def test_params_file_parsing_and_refusals(tmp_path):
    f = tmp_path / 'p.yaml'
    f.write_text('/**:\n  ros__parameters:\n    use_sim_time: true\n'
                 '/**/face_loop:\n  ros__parameters:\n    heating:\n      kp: 0.07\n'
                 'chamber:\n  air_loop:\n    ros__parameters:\n      kp: 30.5\n')
    loaded = load_params_file(f)
    assert loaded == {'/**': {'use_sim_time': True}, '/**/face_loop': {'heating.kp': 0.07},
                      'chamber/air_loop': {'kp': 30.5}}
    assert params_for('/chamber/face_loop', loaded) == {'use_sim_time': True, 'heating.kp': 0.07}
    assert params_for('/chamber/air_loop', loaded) == {'use_sim_time': True, 'kp': 30.5}
    assert params_for('/other/air_loop', loaded) == {'use_sim_time': True}
    cases = {
        '/**/air_loop:\n  ros__parameters:\n    kp: [1, 2\n':
            f"params file {f}:4: not valid YAML (expected ',' or ']', but got '<stream end>')",
        '/**/air_loop:\n  ros__parameters:\n    kp: [1, "a"]\n':
            f"params file {f}: /**/air_loop: kp = [1, 'a']: a list parameter holds values of "
            'one type',
        '- 1\n- 2\n': f'params file {f}: expected node names mapping to "ros__parameters:"',
        '/**/air_loop:\n  ros__parameters:\n    kp:\n':
            f'params file {f}: /**/air_loop: kp has no value',
    }
    from peltier_chamber.core.errors import ConfigError
    for text, message in cases.items():
        f.write_text(text)
        with pytest.raises(ConfigError) as err:
            load_params_file(f)
        assert str(err.value).startswith(message), str(err.value)
    with pytest.raises(ConfigError, match=re.escape(f'params file {tmp_path}/none.yaml: cannot '
                                                    'read: No such file or directory')):
        load_params_file(tmp_path / 'none.yaml')


def test_node_name_matching_is_rcl_s(context, tmp_path):
    """The sections our matcher gives a node are those rcl gives it (checked on rcl's own
    overrides of a node created with the file)."""
    f = tmp_path / 'p.yaml'
    f.write_text('/**:\n  ros__parameters:\n    a_all: 1\n'
                 '/**/face_loop:\n  ros__parameters:\n    b_any_ns: 2\n'
                 '/*/face_loop:\n  ros__parameters:\n    c_one_ns: 3\n'
                 '/chamber/face_loop:\n  ros__parameters:\n    d_exact: 4\n'
                 'face_loop:\n  ros__parameters:\n    e_bare: 5\n'
                 '/a/*:\n  ros__parameters:\n    f_star_name: 6\n')
    loaded = load_params_file(f)
    for ns in ('/', '/chamber', '/a', '/a/b'):
        node = rclpy.create_node('face_loop', namespace=ns, context=context,
                                 cli_args=['--ros-args', '--params-file', str(f)])
        try:
            ours = params_for(node.get_fully_qualified_name(), loaded)
            assert set(ours) == set(node._parameter_overrides), ns
        finally:
            node.destroy_node()
    assert node_pattern_matches('/**', '/x/y/z') and not node_pattern_matches('/*/n', '/n')


def test_a_node_refuses_an_unknown_key_with_key_node_and_file(ros_env, tmp_path):
    f = tmp_path / 'bad.yaml'
    f.write_text('/**/air_loop:\n  ros__parameters:\n    kpp: 3.0\n    measurement_filter: 2\n')
    p = subprocess.run([sys.executable, '-m', 'peltier_chamber.nodes', 'air_loop', '--ros-args',
                        '-r', '__ns:=/chamber', '--params-file', str(f)], env=ros_env, cwd=REPO,
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    line = one_line(p.stderr)
    assert re.fullmatch(re.escape(
        f"air_loop: error: params file {f}: node /chamber/air_loop has no parameter 'kpp' (did "
        "you mean 'kp'?); also unknown: measurement_filter: fix or remove the key (the node "
        'declares ') + r'\d+' + re.escape(' parameters; list them with "ros2 param list '
                                          '/chamber/air_loop")'), line), line


def test_a_node_refuses_a_malformed_params_file_before_rcl(ros_env, tmp_path):
    f = tmp_path / 'm.yaml'
    f.write_text('/**/face_loop:\n  ros__parameters:\n    kp: {1\n')
    p = subprocess.run([sys.executable, '-m', 'peltier_chamber.nodes', 'face_loop', '--ros-args',
                        '--params-file', str(f)], env=ros_env, cwd=REPO, capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 2
    assert one_line(p.stderr).startswith(f'face_loop: error: params file {f}:4: not valid YAML')


# --- chamber_bringup: refusals ---------------------------------------------------------------

def test_bringup_bad_inputs_are_one_line(ros_env, tmp_path, capsys):
    prof = write_profile(tmp_path / 'p.csv', [(0, 10), (600, 11)])
    a_file = tmp_path / 'a_file'
    a_file.write_text('x')
    typo = tmp_path / 'typo.yaml'
    typo.write_text('/**/air_lop:\n  ros__parameters:\n    kp: 3.0\n')
    cases = [
        (['--ros-args', '-p', 'kp:=3.0'], 'chamber_bringup: error: --ros-args -p: '
         'chamber_bringup takes only --params-file FILE there'),
        (['--params-file', str(typo)], f"chamber_bringup: error: params file {typo}: section "
         "'/**/air_lop' matches no node of chamber /chamber"),
        (['--bag', str(a_file)], f'chamber_bringup: error: {a_file}: Not a directory (a file '
         'stands where a directory is needed: choose another path)'),
        (['--plant', 'hardware', '--port', '/dev/does-not-exist'], 'chamber_bringup: error: '
         '--port /dev/does-not-exist: no such device (is the ESP32 plugged in?'),
        (['--plant', 'hardware'], "chamber_bringup: error: --plant hardware needs --port DEV"),
        (['--namespace', 'bad//ns'], "chamber_bringup: error: --namespace '/bad//ns': a ROS "
         'namespace'),
        (['--duration-h', '-1'], 'chamber_bringup: error: --duration-h -1.0: a duration > 0 h'),
        (['--real-time-factor', '-1'], 'chamber_bringup: error: --real-time-factor -1.0: 0 '),
    ]
    for args, start in cases:
        assert bringup.main(['--profile', prof, *args]) == 2, args
        line = one_line(capsys.readouterr().err)
        assert line.startswith(start), (args, line)


def test_run_bad_inputs_are_one_line_and_leave_no_bag_folder(ros_env, tmp_path, capsys):
    """peltier-chamber run's own refusals (the options chamber_bringup does not have, and the
    trial's through run): exit 2, one line naming the option, no bag folder made."""
    prof = write_profile(tmp_path / 'p.csv', [(0, 10), (600, 11)])
    bag = tmp_path / 'bags' / 'trial'
    cases = [
        (['--flush-interval-s', '0'], 'peltier-chamber run: error: --flush-interval-s 0: the '
         'wall time between bag parts must be 1-3600 s'),
        (['--domain-id', '300'], 'peltier-chamber run: error: --domain-id 300: a ROS domain '
         'is 0-232'),
        (['--real-time-factor', '-1'], 'peltier-chamber run: error: --real-time-factor -1.0'),
        (['--load-kg', '-3'], 'peltier-chamber run: error: --load-kg -3.0'),
        (['--ambient', '200'], 'peltier-chamber run: error: --ambient 200.0'),
    ]
    for args, start in cases:
        assert cli_main(['run', '--profile', prof, '--bag', str(bag), *args]) == 2, args
        line = one_line(capsys.readouterr().err)
        assert line.startswith(start), (args, line)
        assert not (tmp_path / 'bags').exists(), args


def test_run_takes_a_free_domain_of_its_own_and_refuses_a_busy_one(ros_env, monkeypatch):
    """isolate(): a given domain where another node runs is refused with the reason; without
    --domain-id the run takes a free one of 215-232 / 150-214 and sets it before any node
    starts (ROS_DOMAIN_ID, which --processes children inherit)."""
    from peltier_chamber.cli.run import isolate
    from peltier_chamber.core.errors import ConfigError
    busy = int(ros_env['ROS_DOMAIN_ID'])
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=busy)
    try:
        tool = rclpy.create_node('someone_elses_tool', context=ctx)   # kept alive
        with pytest.raises(ConfigError, match=f'--domain-id {busy}: other ROS nodes run on '
                           'that domain'):
            isolate(busy)
        tool.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    chosen = isolate(None)
    assert 150 <= chosen <= 232 and os.environ['ROS_DOMAIN_ID'] == str(chosen)


def test_bringup_unknown_key_leaves_no_bag_folder(ros_env, tmp_path, capfd):
    prof = write_profile(tmp_path / 'p.csv', [(0, 10), (600, 11)])
    f = tmp_path / 'bad.yaml'
    f.write_text('/**/face_loop:\n  ros__parameters:\n    min_dwel_s: 60.0\n')
    bag = tmp_path / 'bags' / 'trial'
    assert bringup.main(['--profile', prof, '--params-file', str(f), '--bag', str(bag)]) == 2
    err = capfd.readouterr().err
    assert 'Traceback' not in err
    assert (f"chamber_bringup: error: params file {f}: node /chamber/face_loop has no parameter "
            "'min_dwel_s' (did you mean 'min_dwell_s'?)") in err
    assert not (tmp_path / 'bags').exists()


def test_bringup_processes_a_node_refusing_its_params_is_exit_2(ros_env, tmp_path):
    prof = write_profile(tmp_path / 'p.csv', [(0, 10), (600, 11)])
    f = tmp_path / 'bad.yaml'
    f.write_text('/**/air_loop:\n  ros__parameters:\n    kpp: 3.0\n')
    p = subprocess.run([sys.executable, '-m', 'peltier_chamber.nodes.bringup_main', '--profile',
                        prof, '--processes', '--params-file', str(f)], env=ros_env, cwd=REPO,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, p.stderr[-2000:]
    assert (f"air_loop: error: params file {f}: node /chamber/air_loop has no parameter 'kpp' "
            "(did you mean 'kp'?)") in p.stderr
    assert p.stderr.rstrip().endswith('chamber_bringup: air_loop exited with 2')
    assert 'Traceback' not in p.stderr


def test_bringup_refuses_a_namespace_whose_clock_has_a_publisher(context, capfd, tmp_path,
                                                                 monkeypatch):
    # the watch ends at the first finding: a long window costs nothing here and keeps a slow
    # discovery on a loaded machine from starting the chamber
    monkeypatch.setattr(bringup, 'GRAPH_WATCH_S', 30.0)
    from rosgraph_msgs.msg import Clock as ClockMsg
    from peltier_chamber.nodes.common import CLOCK_QOS
    prof = write_profile(tmp_path / 'p.csv', [(0, 10), (600, 11)])
    other = rclpy.create_node('plant_sim', namespace='/chamber', context=context)
    a_clock = rclpy.create_node('plant_sim', namespace='/a', context=context)
    try:
        other.create_publisher(ClockMsg, '/clock', CLOCK_QOS)
        a_clock.create_publisher(ClockMsg, '/a/clock', CLOCK_QOS)
        for ns in ('/chamber', '/elsewhere'):     # a single chamber uses /clock too
            assert bringup.main(['--profile', prof, '--namespace', ns]) == 2
            line = one_line(capfd.readouterr().err)
            assert line.startswith('chamber_bringup: error: /clock already has a publisher '
                                   '(/chamber/plant_sim)'), line
            assert 'start this one with another ROS_DOMAIN_ID' in line
        # several chambers use <ns>/clock: /a is taken, /b and /c are free
        probe = rclpy.create_node('probe', context=context)
        try:
            specs = bringup.specs_from_args(bringup.build_parser().parse_args(
                ['--profile', prof, '--namespace', '/a', '--namespace', '/b']))
            found = bringup.busy_clocks(probe, specs, wait_s=10.0)
            assert found == ['/a/clock already has a publisher (/a/plant_sim)',
                             'namespace /a already has /a/plant_sim']
            free = [s for s in specs if s.namespace == '/b']
            t0 = time.monotonic()
            assert bringup.busy_clocks(probe, free, wait_s=0.3) == []
            assert time.monotonic() - t0 >= 0.3
        finally:
            probe.destroy_node()
    finally:
        other.destroy_node()
        a_clock.destroy_node()


# --- chamber_bringup: params file for the whole chamber, the end of the trial --------------

def test_params_file_applies_to_every_node_and_options_win(context, tmp_path):
    prof = write_profile(tmp_path / 'p.csv', [(0, 10), (3600, 12)])
    f = tmp_path / 'chamber.yaml'
    f.write_text('/**/air_loop:\n  ros__parameters:\n    kp: 30.5\n    controller_set: '
                 'baseline-simc\n/**/face_loop:\n  ros__parameters:\n    controller_set: '
                 'baseline-simc\n    min_dwell_s: 60.0\n    cooling:\n      kp: 0.3\n'
                 '/**/plant_sim:\n  ros__parameters:\n    seed: 7\n    ambient_c: 25.0\n'
                 '    duty_timeout_s: 5.0\n')
    ap = bringup.build_parser()
    argv = ['--profile', prof, '--ambient', '22']
    args = ap.parse_args(argv)
    notes = []
    spec = bringup.apply_params_files(bringup.specs_from_args(args)[0], [str(f)],
                                      bringup.given_options(ap, argv), notes)
    assert (spec.seed, spec.ambient_c, spec.controller_set) == (7, 22.0, 'baseline-simc')
    assert notes == ['--ambient on the command line wins over plant_sim.ambient_c = 25.0 of the '
                     'params file']
    chamber = bringup.InProcessChamber(spec, context)
    try:
        nodes = {n.get_name(): n for n in chamber.nodes}
        get = lambda node, key: nodes[node].get_parameter(key).value  # noqa: E731
        assert get('air_loop', 'kp') == 30.5                      # the file
        assert get('air_loop', 'ti_s') == pytest.approx(9.36 * 60)  # baseline-simc's C_T
        assert get('face_loop', 'min_dwell_s') == 60.0 and get('face_loop', 'cooling.kp') == 0.3
        assert get('face_loop', 'neutral_face_c') == 22.0         # --ambient, not the file
        assert (get('plant_sim', 'seed'), get('plant_sim', 'ambient_c'),
                get('plant_sim', 'duty_timeout_s')) == (7, 22.0, 5.0)
    finally:
        chamber.destroy()


def test_precondition_in_a_params_file_is_the_trials(tmp_path):
    """reference_player's precondition in a params file pre-conditions the trial (the player's
    mode, plant_sim's end a profile's length after the start, trial.json's field), as
    --precondition does; before, only the player held the reference and plant_sim ended the
    trial before its profile started; false turns the default off, as --no-precondition.
    A string is refused by name (bool('false') is True)."""
    prof = write_profile(tmp_path / 'p.csv', [(0, 10), (3600, 12)])
    ap = bringup.build_parser()
    argv = ['--profile', prof]
    default = bringup.specs_from_args(ap.parse_args(argv))[0]
    assert default.precondition is True                     # the default trial
    f = tmp_path / 'off.yaml'
    f.write_text('/**/reference_player:\n  ros__parameters:\n    precondition: false\n')
    spec = bringup.apply_params_files(default, [str(f)], bringup.given_options(ap, argv), [])
    assert spec.precondition is False
    assert spec.parameters()['plant_sim']['duration_from_profile_start'] is False
    argv = ['--profile', prof, '--no-precondition']
    base = bringup.specs_from_args(ap.parse_args(argv))[0]
    assert base.precondition is False
    f.write_text('/**/reference_player:\n  ros__parameters:\n    precondition: true\n')
    notes = []                                             # the command line wins
    assert bringup.apply_params_files(base, [str(f)], bringup.given_options(ap, argv),
                                      notes).precondition is False
    assert notes == ['--precondition on the command line wins over '
                     'reference_player.precondition = True of the params file']
    argv = ['--profile', prof]
    f = tmp_path / 'pc.yaml'
    f.write_text('/**/reference_player:\n  ros__parameters:\n    precondition: true\n')
    spec = bringup.apply_params_files(base, [str(f)], bringup.given_options(ap, argv), [])
    assert spec.precondition is True
    params = spec.parameters()
    assert params['reference_player']['precondition'] is True
    assert params['plant_sim']['duration_from_profile_start'] is True
    f.write_text('/**/reference_player:\n  ros__parameters:\n    precondition: "false"\n')
    with pytest.raises(ConfigError, match=r"reference_player.precondition = 'false': must be "
                                          r"true or false"):
        bringup.apply_params_files(base, [str(f)], bringup.given_options(ap, argv), [])


def test_the_bundled_chamber_params_file_is_accepted_by_every_node(context):
    from peltier_chamber.core.config import config_dir
    f = str(config_dir() / 'chamber.yaml')
    ap = bringup.build_parser()
    spec = bringup.apply_params_files(bringup.specs_from_args(ap.parse_args([]))[0], [f],
                                      set(), [])
    assert spec.extra['air_loop']['measurement_filter_s'] == 20.0
    chamber = bringup.InProcessChamber(spec, context)      # refuses an undeclared key
    try:
        assert sorted(n.get_name() for n in chamber.nodes) == [
            'air_loop', 'face_loop', 'plant_sim', 'reference_player']
    finally:
        chamber.destroy()


def test_bringup_ends_when_the_trial_is_complete_with_progress(ros_env, tmp_path):
    prof = write_profile(tmp_path / 'p.csv', [(0, 10), (7200, 12)])
    f = tmp_path / 'c.yaml'
    f.write_text('/**/plant_sim:\n  ros__parameters:\n    seed: 3\n')
    p = subprocess.run([sys.executable, '-m', 'peltier_chamber.nodes.bringup_main', '--profile',
                        prof, '--duration-h', '0.25', '--no-precondition', '--ros-args',
                        '--params-file', str(f)],
                       env=ros_env, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    assert 'trial complete: 901 samples' in p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.startswith('chamber_bringup: /chamber:')]
    # off a terminal: a line per 10 % reached; the last one says complete at the trial's end
    assert lines and lines[-1].startswith('chamber_bringup: /chamber: 100.0 %  t = 00:15:00 of '
                                          '00:15:00')
    assert lines[-1].endswith('complete') and 'Traceback' not in p.stderr
    assert p.stderr.rstrip().endswith('chamber_bringup: every trial is complete: stopping')


def test_watch_rates_on_a_terminal_and_off_it():
    """ChamberWatch's schedule, on an injected clock: a terminal gets a line a second (10 s on
    real time), a log a line per 10 % of the trial."""
    import io

    class Node:
        def create_subscription(self, *a):
            pass

        def create_timer(self, *a, **k):
            pass

    class Tty(io.StringIO):
        def isatty(self):
            return True
    spec = bringup.ChamberSpec(duration_s=1000.0, initial_air_c=10.0, precondition=False)
    now = [0.0]
    for stream, rtf, expected in ((Tty(), 0.0, 10), (Tty(), 60.0, 1), (io.StringIO(), 0.0, 4)):
        w = bringup.ChamberWatch(Node(), [bringup.replace(spec, real_time_factor=rtf)],
                                 stream=stream, clock=lambda: now[0])
        for i in range(1, 41):         # 10 s of wall time, the trial advances to 40 %
            now[0] += 0.25
            w.t_s['/chamber'] = 10.0 * i
            w.update()
        assert len(w.lines) == expected, (rtf, w.lines)


def test_watch_counts_a_pre_conditioned_trial_by_its_profile():
    """A pre-conditioned chamber's line: 0 % and "pre-conditioning" while the player holds the
    first reference (the chamber's clock runs, the profile's does not), then the profile's
    time against the profile's duration (it said 100 % and a negative ETA once the chamber
    time passed the duration)."""
    import io

    class Node:
        def create_subscription(self, *a):
            pass

        def create_timer(self, *a, **k):
            pass
    spec = bringup.ChamberSpec(duration_s=1000.0, initial_air_c=10.0, precondition=True)
    now = [0.0]
    w = bringup.ChamberWatch(Node(), [spec], stream=io.StringIO(), clock=lambda: now[0])
    w.t_s['/chamber'] = 1500.0                 # chamber time: pre-conditioning for 1500 s
    line = w.line(spec)
    assert '  0.0 %  t = 00:00:00 of 00:16:40' in line and 'pre-conditioning' in line
    w._on_player(spec, {'profile_time_s': '250.0', 'mode': 'profile'})
    w.t_s['/chamber'] = 1750.0
    line = w.line(spec)
    assert ' 25.0 %  t = 00:04:10 of 00:16:40' in line and 'pre-conditioning' not in line
    plain = bringup.replace(spec, precondition=False)     # chamber time, as before
    assert ' 100.0 %' in w.line(plain) or '100.0 %' in w.line(plain)


# --- loops: isolation and controller_set -----------------------------------------------------

def test_a_loop_zeroes_its_output_while_its_clock_is_not_single(context):
    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock as ClockMsg
    from sensor_msgs.msg import Temperature
    from std_msgs.msg import Float64
    from diagnostic_msgs.msg import DiagnosticArray
    from peltier_chamber_msgs.msg import LoopState
    from peltier_chamber.nodes.common import CLOCK_QOS, DATA_QOS, DIAGNOSTICS_QOS, to_stamp
    from peltier_chamber.nodes.face_loop import FaceLoopNode
    loop = FaceLoopNode(namespace='/c', context=context, parameter_overrides=[
        Parameter('use_sim_time', value=True), Parameter('clock_hold_s', value=0.0),
        Parameter('preview', value=False)])        # this test sends no reference_preview
    tool = rclpy.create_node('tool', context=context)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(loop)
    ex.add_node(tool)
    clock = tool.create_publisher(ClockMsg, '/clock', CLOCK_QOS)
    cell = tool.create_publisher(Temperature, '/c/cell_temperature', DATA_QOS)
    ref = tool.create_publisher(Temperature, '/c/cell_reference', DATA_QOS)
    out, diags = [], []
    tool.create_subscription(Float64, '/c/duty', lambda m: out.append([m.data]), DATA_QOS)
    tool.create_subscription(LoopState, '/c/face_loop/state',
                             lambda m: out[-1].extend([m.fault, m.fault_reason]) if out else None,
                             DATA_QOS)
    tool.create_subscription(DiagnosticArray, '/diagnostics', lambda m: diags.extend(
        (s.level, s.message) for s in m.status if s.name == '/c/face_loop'), DIAGNOSTICS_QOS)
    t = [0.0]

    def sample(t_s=None):
        t[0] = t[0] + 1.0 if t_s is None else t_s
        stamp = to_stamp(t[0])
        clock.publish(ClockMsg(clock=stamp))
        for pub, value in ((ref, 30.0), (cell, 20.0)):
            m = Temperature(temperature=value)
            m.header.stamp = stamp
            pub.publish(m)
        n = len(out)
        spin_until(ex, lambda: len(out) > n and len(out[-1]) == 3, 10, f'sample {t[0]}')
        return out[-1]
    try:
        spin_until(ex, lambda: cell.get_subscription_count() and ref.get_subscription_count(),
                   10, 'the loop matched')
        for _ in range(3):
            duty, fault, reason = sample()
        assert duty > 0.0 and not fault                   # heating toward a 30 degC face
        intruder = rclpy.create_node('plant_sim', namespace='/other', context=context)
        intruder.create_publisher(ClockMsg, '/clock', CLOCK_QOS)
        spin_until(ex, lambda: loop.clock_fault, 10, 'the second clock publisher seen')
        duty, fault, reason = sample()
        assert duty == 0.0 and fault
        assert reason == ('2 publishers on /clock (/other/plant_sim, /tool): another chamber or '
                          'simulation on this ROS domain; output zeroed until one is left')
        spin_until(ex, lambda: (b'\x02', f'fault: {reason}') in diags, 5, 'ERROR diagnostics')
        intruder.destroy_node()
        spin_until(ex, lambda: not loop.clock_fault, 10, 'the clock single again')
        assert [sample()[1:] for _ in range(2)] == [[False, '']] * 2
        assert sample()[0] > 0.0                          # resumes: a bumpless restart from 0
        # the clock going backwards: the sample is not computed, the next ones are zeroed
        clock.publish(ClockMsg(clock=to_stamp(1.0)))
        spin_until(ex, lambda: loop.clock_backsteps == 1, 10, 'the backward step seen')
        loop.set_parameters([Parameter('clock_hold_s', value=600.0)])
        duty, fault, reason = sample()
        assert duty == 0.0 and fault and reason.startswith(
            f'the clock (/clock) went backwards by {t[0] - 2.0:g} s (1 backward steps)')
    finally:
        loop.destroy_node()
        tool.destroy_node()


def test_controller_set_switches_the_gains_bumplessly_or_refuses(context):
    from peltier_chamber.core.config import cascade_params
    from peltier_chamber.nodes.air_loop import AirLoopNode
    node = AirLoopNode(namespace='/c', context=context)
    try:
        loop = node.loop
        for k in range(200):                     # a steady state off the setpoint
            u = loop.step(float(k), 10.0, 8.0, face_c=15.0)
        r = node.set_parameters_atomically([Parameter('controller_set', value='baseline-zn')])
        assert r.successful, r.reason
        zn = cascade_params('baseline-zn').air.tuning
        assert node.get_parameter('kp').value == zn.kp == 50.61
        assert node.get_parameter('ti_s').value == pytest.approx(2.34 * 60)
        assert node.loop.params.tuning == zn
        u_next = loop.step(200.0, 10.0, 8.0, face_c=15.0)
        # bumpless: the next output moves as one step of the integral, not by the P change
        # (kp 21.97 -> 50.61 on lambda*r - y = 0.7*10 - 8 would be a jump of about 29 degC)
        assert abs(u_next - u) < 0.2, (u, u_next)
        bad = node.set_parameters_atomically([Parameter('controller_set', value='nope')])
        assert not bad.successful and "unknown controller set 'nope'" in bad.reason
        assert node.get_parameter('controller_set').value == 'baseline-zn'
        assert node.get_parameter('kp').value == 50.61
        mixed = node.set_parameters_atomically([Parameter('controller_set', value='optimized'),
                                                Parameter('kp', value=5.0)])
        assert mixed.successful and node.get_parameter('kp').value == 5.0
        assert node.get_parameter('ti_s').value == pytest.approx(8.02 * 60)
    finally:
        node.destroy_node()


# --- Ctrl-C ----------------------------------------------------------------------------------

@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_mid_trial_prints_no_stack_trace(ros_env, tmp_path, sig):
    """SIGINT (or SIGTERM) while a busy lockstep graph spins in one process: it stops at once,
    exit 0, without '[FATAL] Exception in ... callback' and its partial traceback (what a
    KeyboardInterrupt raised inside a callback gave)."""
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Temperature
    from peltier_chamber.nodes.common import DATA_QOS
    prof = write_profile(tmp_path / 'p.csv', [(h * 3600, 5) for h in range(0, 7 * 24, 6)])
    p = subprocess.Popen([sys.executable, '-m', 'peltier_chamber.nodes.bringup_main',
                          '--profile', prof], env=ros_env, cwd=REPO, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('tool', context=ctx)
    try:
        refs = []
        node.create_subscription(Temperature, '/chamber/reference',
                                 lambda m: refs.append(1), DATA_QOS)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        spin_until(ex, lambda: len(refs) > 200, 60, 'a running trial')
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        _, err = stop(p, sig, 30)
    assert p.returncode == 0, err[-2000:]
    for bad in ('Traceback', 'FATAL', 'Error occurred at', 'KeyboardInterrupt'):
        assert bad not in err, err[-3000:]


def test_run_ends_with_one_line_on_the_alarms(tmp_path):
    """run's last lines: how many alarms were raised and which are still active (from
    alarms.jsonl, a resume's earlier ones too)."""
    from peltier_chamber.cli.run import alarm_summary
    from peltier_chamber.core.alarms import AlarmMonitor, AlarmParams, AlarmSink
    path = tmp_path / 'alarms.jsonl'
    assert alarm_summary(tmp_path) == f'alarms: 0 raised, none active at the end ({path})'
    m = AlarmMonitor(AlarmParams(start_block_s=0.0, deviation_hold_s=10.0, clear_hold_s=5.0,
                                 fault_hold_s=0.0))
    sink = AlarmSink(path)
    for t in range(0, 100):       # a deviation raised at 10 s, cleared at 65 s; a fault at 80 s
        for e in m.step(float(t), 5.0, 7.0 if t < 60 else 5.0,
                        fault_flags={'air_loop': t >= 80}):
            sink.emit(e)
    sink.close()
    assert alarm_summary(tmp_path) == ('alarms: 2 raised, 1 active at the end: '
                                       f'sensor_fault/air_loop ({path})')


def test_a_recorded_chamber_starts_once_its_recorder_reads_every_topic(tmp_path):
    """chamber_bringup --bag: plant_sim's first sample waits for the recorder's word on
    lockstep_ready too (said once each per-sample topic's subscription has matched its
    publisher), so a publisher the recorder discovered late costs no sample of the bag."""
    from peltier_chamber.nodes.recorder import CYCLE_TOPICS
    prof = write_profile(tmp_path / 'p.csv', [(0, 10), (600, 11)])
    spec = bringup.ChamberSpec(profile=prof, bag=str(tmp_path / 'bag')).resolved()
    assert spec.parameters()['plant_sim']['wait_ready_nodes'].split() == [
        'reference_player', 'air_loop', 'face_loop', 'recorder']
    assert 'wait_ready_nodes' not in bringup.ChamberSpec(profile=prof).resolved().parameters()[
        'plant_sim']
    assert set(CYCLE_TOPICS) == {'/clock', 'reference', 'air_temperature', 'cell_temperature',
                                 'cell_reference', 'duty', 'air_loop/state', 'face_loop/state'}
