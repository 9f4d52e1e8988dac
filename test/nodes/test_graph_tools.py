"""The graph steered and stopped from other OS processes, as `ros2 topic pub`, `ros2 param set`
and Ctrl-C would: this pytest process is the "other tool", the chamber runs in a subprocess."""
import signal
import subprocess
import time

import pytest

from test.nodes.graph_helpers import alive, children_of, start, stop, wait_for, \
    write_profile

rclpy = pytest.importorskip('rclpy')
from rcl_interfaces.msg import Parameter as ParameterMsg  # noqa: E402
from rcl_interfaces.msg import ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import GetParameters, SetParameters  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from sensor_msgs.msg import Temperature  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from peltier_chamber.nodes.common import DATA_QOS  # noqa: E402


@pytest.fixture
def env(ros_env):
    """This test's ROS domain (test/conftest.py), as an environment for the processes."""
    return ros_env


@pytest.fixture
def tool(env):
    """An rclpy node in this process: the other ROS tool."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('test_tool', context=ctx)
    from rclpy.executors import SingleThreadedExecutor
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    node.spin = lambda: ex.spin_once(timeout_sec=0.02)
    yield node
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)


def call(node, client, request, timeout_s=10.0):
    wait_for(client.service_is_ready, timeout_s, node.spin, f'service {client.srv_name}')
    fut = client.call_async(request)
    wait_for(fut.done, timeout_s, node.spin, f'response of {client.srv_name}')
    return fut.result()


def double(name, value):
    return ParameterMsg(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                                        double_value=value))


def test_setpoint_hold_resume_retune_and_diagnostics_from_another_process(env, tool, tmp_path):
    prof = write_profile(tmp_path / 'p.csv', [(0, 10), (18000, 15), (36000, 20)])  # 10-h ramp
    bringup = start(['-m', 'peltier_chamber.nodes.bringup_main', '--profile', prof,
                     '--real-time-factor', '10'], env)   # 100 ms of wall time per sample
    try:
        refs, diags = [], {}
        tool.create_subscription(Temperature, '/chamber/reference',
                                 lambda m: refs.append(m.temperature), DATA_QOS)
        tool.create_subscription(DiagnosticArray, '/diagnostics', lambda m: diags.update(
            {s.name: s for s in m.status}), 10)
        wait_for(lambda: len(refs) > 5, 60, tool.spin, 'references from the chamber')
        assert 10.0 <= refs[-1] < 10.1                          # the ramp's start

        # manual hold from another process: effective from the next control sample
        pub = tool.create_publisher(Float64, '/chamber/setpoint', DATA_QOS)
        wait_for(lambda: pub.get_subscription_count() > 0, 10, tool.spin, 'setpoint matched')
        n_before = len(refs)
        pub.publish(Float64(data=4.5))
        wait_for(lambda: refs[-1] == 4.5, 10, tool.spin, 'the manual hold')
        first = refs.index(4.5, n_before)
        assert first - n_before <= 2             # at most the sample in flight, then the hold
        n_hold = len(refs)
        wait_for(lambda: len(refs) > n_hold + 10, 10, tool.spin, 'more references')
        assert set(refs[first:]) == {4.5}

        # out-of-range setpoint: refused, the hold stays
        pub.publish(Float64(data=95.0))
        n = len(refs)
        wait_for(lambda: len(refs) > n + 10, 10, tool.spin, 'references after a bad setpoint')
        assert set(refs[n:]) == {4.5}

        # resume: back to the profile where it was left (its clock stood still)
        r = call(tool, tool.create_client(Trigger, '/chamber/reference_player/resume'),
                 Trigger.Request())
        assert r.success
        wait_for(lambda: refs[-1] != 4.5, 10, tool.spin, 'the profile again')
        assert 10.0 <= refs[-1] < 10.2

        # ros2 param set from another process: a valid gain retunes, invalid ones are refused
        setp = tool.create_client(SetParameters, '/chamber/air_loop/set_parameters')
        getp = tool.create_client(GetParameters, '/chamber/air_loop/get_parameters')
        res = call(tool, setp, SetParameters.Request(parameters=[double('kp', 25.0)]))
        assert res.results[0].successful, res.results[0].reason
        bad = call(tool, setp, SetParameters.Request(parameters=[double('kp', -3.0)]))
        assert not bad.results[0].successful and bad.results[0].reason
        bad = call(tool, setp, SetParameters.Request(parameters=[double('lambda', 1.5)]))
        assert not bad.results[0].successful
        ro = call(tool, setp, SetParameters.Request(parameters=[double('dt_s', 2.0)]))
        assert not ro.results[0].successful and 'read-only' in ro.results[0].reason
        got = call(tool, getp, GetParameters.Request(names=['kp', 'lambda', 'dt_s']))
        assert [v.double_value for v in got.values] == [25.0, 0.38, 1.0]
        # controller_set on the running loop: every gain of that set, in one change
        cset = ParameterMsg(name='controller_set', value=ParameterValue(
            type=ParameterType.PARAMETER_STRING, string_value='baseline-simc'))
        res = call(tool, setp, SetParameters.Request(parameters=[cset]))
        assert res.results[0].successful, res.results[0].reason
        got = call(tool, getp, GetParameters.Request(names=['kp', 'lambda', 'ti_s']))
        assert [v.double_value for v in got.values] == pytest.approx([21.55, 0.70, 9.36 * 60])

        # every node reports on /diagnostics
        names = {f'/chamber/{n}' for n in ('reference_player', 'air_loop', 'face_loop',
                                           'plant_sim')}
        wait_for(lambda: names <= set(diags), 10, tool.spin, f'diagnostics of {names}')
        wait_for(lambda: diags['/chamber/reference_player'].message.startswith('playing'), 5,
                 tool.spin, 'the player to report playing after the resume')
        assert diags['/chamber/plant_sim'].level == b'\x00'       # OK: no duty timeouts
    finally:
        out, err = stop(bringup)
    assert bringup.returncode == 0, err[-2000:]


@pytest.mark.parametrize('processes', [True, False])
def test_ctrl_c_mid_trial_stops_every_process(env, tool, tmp_path, processes):
    prof = write_profile(tmp_path / 'p.csv', [(h * 3600, 5) for h in range(0, 7 * 24, 6)])  # a week
    args = ['-m', 'peltier_chamber.nodes.bringup_main', '--profile', prof]
    bringup = start(args + (['--processes'] if processes else []), env)
    try:
        refs = []
        tool.create_subscription(Temperature, '/chamber/reference',
                                 lambda m: refs.append(m.temperature), DATA_QOS)
        wait_for(lambda: len(refs) > 50, 60, tool.spin, 'a running trial')
        assert len(children_of(bringup.pid, planner=False)) == (4 if processes else 0)
        # the nodes, and the player's planner if it still plans the week (ended with it)
        kids = children_of(bringup.pid) + [g for k in children_of(bringup.pid)
                                           for g in children_of(k)]
    finally:
        out, err = stop(bringup, signal.SIGINT)
    assert bringup.returncode == 0, err[-2000:]
    time.sleep(0.2)
    assert [k for k in kids if alive(k)] == []


def test_bad_profile_is_refused_before_anything_starts(env, tmp_path):
    bad = tmp_path / 'bad.csv'
    bad.write_text('time_s,temperature_c\n0,5\n60,abc\n')
    for cmd in (['-m', 'peltier_chamber', 'run', '--profile', str(bad)],
                ['-m', 'peltier_chamber.nodes', 'reference_player', '--ros-args', '-p',
                 f'profile:={bad}']):
        p = start(cmd, env)
        out, err = p.communicate(timeout=60)
        assert p.returncode == 2, (cmd, err)
        assert f'{bad}:3:' in err and 'not a number' in err, err


def test_a_plan_file_of_another_trace_is_refused_before_anything_starts(env, tmp_path):
    import json
    from peltier_chamber.core.planning import plan_profile
    from peltier_chamber.core.profiles import load_profile
    trace, other = tmp_path / 'trace.csv', tmp_path / 'other.csv'
    trace.write_text('time_s,temperature_c\n0,5\n3600,6\n')
    other.write_text('time_s,temperature_c\n0,5\n3600,7\n')
    plan = tmp_path / 'other.plan.json'
    plan.write_text(json.dumps(plan_profile(load_profile(other)).to_dict(trajectories=False)))
    for cmd, prefix in (
            (['-m', 'peltier_chamber', 'run', '--profile', str(trace), '--no-bag',
              '--plan-file', str(plan)], '--plan-file: '),
            (['-m', 'peltier_chamber.nodes', 'reference_player', '--ros-args', '-p',
              f'profile:={trace}', '-p', f'plan_file:={plan}'], '')):
        p = start(cmd, env)
        out, err = p.communicate(timeout=60)
        assert p.returncode == 2, (cmd, err)
        assert f'{prefix}plan {plan}: profile_sha256 ' in err, err
        assert f'is not the trace played ({trace}: ' in err, err


def test_a_node_loads_the_bundled_params_file_and_refuses_bad_values(env, tool, tmp_path):
    params = tmp_path / 'air.yaml'
    params.write_text('/**/air_loop:\n  ros__parameters:\n    kp: 30.5\n    ti_s: 600.0\n')
    from peltier_chamber.core.config import config_dir
    node = start(['-m', 'peltier_chamber.nodes', 'air_loop', '--ros-args', '-r',
                  '__ns:=/chamber', '--params-file', str(config_dir() / 'chamber.yaml'),
                  '--params-file', str(params)], env)
    try:
        getp = tool.create_client(GetParameters, '/chamber/air_loop/get_parameters')
        got = call(tool, getp, GetParameters.Request(
            names=['kp', 'ti_s', 'measurement_filter_s', 'controller_set']), timeout_s=30)
        assert [v.double_value for v in got.values[:3]] == [30.5, 600.0, 20.0]
        assert got.values[3].string_value == 'optimized'
    finally:
        stop(node)
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**/air_loop:\n  ros__parameters:\n    lambda: 3.0\n')
    p = start(['-m', 'peltier_chamber.nodes', 'air_loop', '--ros-args', '--params-file',
               str(bad)], env)
    out, err = p.communicate(timeout=60)
    assert p.returncode != 0 and 'lambda' in err
