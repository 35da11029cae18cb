"""The node's log lines: rclpy's rcutils logging, without its search for the caller.

rclpy's ``RcutilsLogger.log`` finds the calling frame with ``inspect.getframeinfo``,
which looks up the caller's module and source lines: the first call in a process
scans every loaded module (70 ms with the node's 1,100 modules, on the start-up's
critical path) and every later call costs 0.5-1 ms.  A :class:`NodeLog` hands the
same severity, logger name, message and caller (function, file, line: the frame
that called it) to the same rcutils call, so that a line reaches the console and
``/rosout`` as before, in microseconds.  It has none of rclpy's per-call filters
(``once``, ``throttle_duration_sec``): the node throttles its warnings itself.
"""

import inspect
import os

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.logging import LoggingSeverity

__all__ = ['NodeLog']


class NodeLog:
    """Log lines of one named logger (a node's: ``node.get_logger().name``).

    :param name: the logger's name
    """

    def __init__(self, name: str) -> None:
        self.name = name

    def info(self, message: str) -> bool:
        """Log ``message`` at INFO; return whether the logger's level let it through."""
        return self._log(LoggingSeverity.INFO, message)

    def warning(self, message: str) -> bool:
        """Log ``message`` at WARN; return whether the logger's level let it through."""
        return self._log(LoggingSeverity.WARN, message)

    def error(self, message: str) -> bool:
        """Log ``message`` at ERROR; return whether the logger's level let it through."""
        return self._log(LoggingSeverity.ERROR, message)

    def _log(self, severity: LoggingSeverity, message: str) -> bool:
        if not _rclpy.rclpy_logging_logger_is_enabled_for(self.name, severity):
            return False
        caller = inspect.currentframe().f_back.f_back  # who called info(), warning(), error()
        code = caller.f_code
        _rclpy.rclpy_logging_rcutils_log(severity, self.name, str(message), code.co_name,
                                         os.path.abspath(code.co_filename), caller.f_lineno)
        return True
