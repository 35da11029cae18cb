"""The node's log lines: rcutils' output, with the caller rclpy's logger would name."""

import os
import subprocess
import sys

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
