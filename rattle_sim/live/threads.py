"""Names of the node's threads, as the operating system shows them (``top -H``, ``/proc``).

Python's thread names are its own; :func:`name_this_thread` also gives the calling
thread a kernel-level name (Linux ``prctl(PR_SET_NAME)``), so that a profile of the
node's process tells its threads apart.  Elsewhere it does nothing.
"""

import ctypes
import ctypes.util
import sys

__all__ = ['name_this_thread']

#: ``prctl`` option that names the calling thread (``linux/prctl.h``).
_PR_SET_NAME = 15

#: The longest name the kernel keeps (16 bytes with the terminating zero).
_NAME_MAX = 15


def name_this_thread(name: str) -> None:
    """Give the calling thread the operating-system name ``name`` (cut to 15 characters)."""
    if not sys.platform.startswith('linux'):
        return
    try:
        libc = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6', use_errno=True)
        libc.prctl(_PR_SET_NAME, ctypes.c_char_p(name.encode()[:_NAME_MAX]), 0, 0, 0)
    except (OSError, AttributeError):
        pass
