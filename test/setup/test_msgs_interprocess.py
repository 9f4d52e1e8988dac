"""A peltier_chamber_msgs message crosses from one OS process to another, fields intact."""
import subprocess
import sys

from test.ros_isolation import isolated_env

PUB = r'''
import sys, time, rclpy
from peltier_chamber_msgs.msg import LoopState
rclpy.init()
node = rclpy.create_node('pub_probe')
pub = node.create_publisher(LoopState, 'loop_state_probe', 10)
msg = LoopState(loop='C_Dc', branch='cooling', reference=-3.25, measurement=-2.5,
                prediction=-2.75, p_term=0.125, i_term=-0.5, d_term=0.0625,
                output_unclipped=-1.25, output=-1.0, saturated=True, fault=False)
deadline = time.monotonic() + 30
while time.monotonic() < deadline:
    pub.publish(msg)
    rclpy.spin_once(node, timeout_sec=0.05)
    if sys.stdin.closed:
        break
rclpy.shutdown()
'''

SUB = r'''
import time, rclpy
from peltier_chamber_msgs.msg import LoopState
rclpy.init()
node = rclpy.create_node('sub_probe')
got = []
node.create_subscription(LoopState, 'loop_state_probe', got.append, 10)
deadline = time.monotonic() + 30
while not got and time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.1)
m = got[0]
print(m.loop, m.branch, m.reference, m.measurement, m.prediction, m.p_term, m.i_term, m.d_term,
      m.output_unclipped, m.output, m.saturated, m.fault)
rclpy.shutdown()
'''


def test_loop_state_crosses_processes():
    env = isolated_env()
    pub = subprocess.Popen([sys.executable, '-c', PUB], env=env, stdin=subprocess.PIPE,
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        out = subprocess.run([sys.executable, '-c', SUB], env=env, capture_output=True,
                             text=True, timeout=60)
    finally:
        pub.kill()
        pub.wait(timeout=10)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ['C_Dc', 'cooling', '-3.25', '-2.5', '-2.75', '0.125', '-0.5',
                                  '0.0625', '-1.25', '-1.0', 'True', 'False']
