"""Running a tool in a child process and measuring its own peak memory.

``getrusage``'s ``ru_maxrss`` of a child is no measure of what the child used:
the kernel charges it with the resident set of the process it was forked from
(at ``exec``, the old address space's high-water mark is kept), so a tool
started from a large test run or benchmark would look as large as its parent.
The child here reports ``VmHWM`` of its own address space instead, which a
new program starts afresh (Linux ``/proc``).
"""

import os
from pathlib import Path
import subprocess
import sys
import tempfile
from typing import Mapping, Sequence, Union

__all__ = ['run_measuring_peak']

#: The child: run ``module.main(argv)``, then write its VmHWM [kB] to a file.
_PROBE = """import importlib, pathlib, sys
main = importlib.import_module(sys.argv[2]).main
try:
    code = main(sys.argv[3:])
finally:
    status = pathlib.Path('/proc/self/status').read_text()
    hwm = [line for line in status.splitlines() if line.startswith('VmHWM:')]
    pathlib.Path(sys.argv[1]).write_text(hwm[0].split()[1] if hwm else '-1')
sys.exit(code)
"""


def run_measuring_peak(module: str, argv: Sequence[str], *, timeout_s: float = 600.0,
                       env: Union[Mapping[str, str], None] = None) -> tuple:
    """Run ``module.main(argv)`` in a new Python process; return its result and peak memory.

    :param module: a module with ``main(argv) -> exit code``, e.g. ``rattle_sim.ros.analysis``
    :param argv: its arguments
    :param timeout_s: give up after this long [s]
    :param env: more environment variables for the child (``ROS_DOMAIN_ID``, say)
    :return: ``(completed process (text output), peak resident set [kB], -1 if unknown)``
    """
    with tempfile.TemporaryDirectory(prefix='rattle_peak_') as tmp:
        peak = Path(tmp) / 'peak_kb'
        proc = subprocess.run([sys.executable, '-c', _PROBE, str(peak), module, *argv],
                              capture_output=True, text=True, timeout=timeout_s,
                              env={**os.environ, **(env or {})})
        kb = int(peak.read_text()) if peak.exists() else -1
    return proc, kb
