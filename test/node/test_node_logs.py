"""The node's log lines: rcutils' output, with the caller rclpy's logger would name."""

import os
import subprocess
import sys

from ros_harness import next_domain_id, ros_env

SCRIPT = """
import rclpy
from rattle_sim.ros.logs import NodeLog
rclpy.init()
log = NodeLog('probe')
def speak():
    log.info('an info line')
    log.warning('a warning line')
    log.error('an error line')
speak()
rclpy.logging.set_logger_level('probe', rclpy.logging.LoggingSeverity.ERROR)
assert log.info('hidden') is False and log.error('shown') is True
rclpy.shutdown()
"""


def test_a_log_line_names_its_severity_logger_and_caller():
    env = dict(os.environ, RCUTILS_CONSOLE_OUTPUT_FORMAT=(
        '{severity}|{name}|{function_name}|{file_name}|{line_number}|{message}'))
    result = subprocess.run([sys.executable, '-c', SCRIPT], capture_output=True, text=True,
                            env=env, timeout=60)
    assert result.returncode == 0, result.stderr
    lines = [line.split('|') for line in result.stderr.splitlines() if line.count('|') == 5]
    assert [(s, n, f, line, m) for s, n, f, _, line, m in lines] == [
        ('INFO', 'probe', 'speak', '7', 'an info line'),
        ('WARN', 'probe', 'speak', '8', 'a warning line'),
        ('ERROR', 'probe', 'speak', '9', 'an error line'),
        ('ERROR', 'probe', '<module>', '12', 'shown')]


ROSOUT = """
import rclpy
from rcl_interfaces.msg import Log
from rattle_sim.ros.logs import NodeLog
rclpy.init()
node = rclpy.create_node('log_probe')
got = []
node.create_subscription(Log, '/rosout', got.append, 100)
log = NodeLog(node.get_logger().name)
for _ in range(50):
    rclpy.spin_once(node, timeout_sec=0.1)
    if node.count_publishers('/rosout'):
        break
log.warning('to rosout')
for _ in range(50):
    rclpy.spin_once(node, timeout_sec=0.1)
    if got:
        break
print([(m.level, m.name, m.function, m.msg) for m in got if m.name == 'log_probe'])
"""


def test_a_node_s_log_line_reaches_rosout():
    result = subprocess.run([sys.executable, '-c', ROSOUT], capture_output=True, text=True,
                            env=ros_env(next_domain_id()), timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[(30, 'log_probe', '<module>', 'to rosout')]"
