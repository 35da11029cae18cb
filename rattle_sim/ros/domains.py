"""Private ROS domains: an id that no other process on this machine holds, by a file lock.

Tests that start ``sim_node`` run side by side: pytest-xdist workers, the packages that
``colcon test`` runs in parallel, two terminals.  Each gives its node a ROS domain of its
own so that they never see each other's topics; an id picked from the process id alone
can meet another process's.  :func:`claim` takes an id whose lock file no one holds
(``flock``, released by :meth:`DomainClaim.release` or when the process ends, SIGKILL
included), starting after the id this process claimed last so that a domain just left
is not reused at once.

If the lock folder cannot be written (a read-only ``/tmp``), ids are handed out in turn
without a lock, as before.
"""

import errno
import fcntl
import os
from pathlib import Path
import tempfile
from typing import Optional

from rattle_sim.errors import InputError, NodeError

#: The highest ROS domain id that Fast DDS takes: its ports, 7400 + 250 id + offsets, must
#: stay below 65536.
MAX_DOMAIN_ID = 232

#: Where the lock files live: one folder per user, one file per domain id.
LOCK_DIR = Path(tempfile.gettempdir()) / f'rattle_sim-domains-{os.getuid()}'

#: Where the next claim starts looking, as an offset into the range.
_next = (os.getpid() * 7) % 101


class DomainClaim:
    """A ROS domain id held by this process until :meth:`release` (or until it is dropped).

    ``with claim(...) as domain_id:`` holds it for the block.

    :param domain_id: the id
    :param lock: the open, locked file that holds it (None: not locked)
    """

    def __init__(self, domain_id: int, lock: Optional[int]) -> None:
        self.domain_id = domain_id
        self._lock = lock

    def release(self) -> None:
        """Let other processes take the id (idempotent)."""
        if self._lock is not None:
            os.close(self._lock)  # closing the descriptor drops its flock
            self._lock = None

    def __del__(self) -> None:
        self.release()

    def __enter__(self) -> int:
        return self.domain_id

    def __exit__(self, *exc) -> None:
        self.release()

    def __repr__(self) -> str:
        return f'DomainClaim({self.domain_id})'


def _try_lock(domain_id: int) -> Optional[int]:
    """Return a descriptor holding the id's lock, or None if another process holds it."""
    fd = os.open(LOCK_DIR / f'{domain_id}.lock', os.O_RDWR | os.O_CREAT, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        os.close(fd)
        if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            return None
        raise
    return fd


def claim(first: int, last: int) -> DomainClaim:
    """Claim a ROS domain id in ``first .. last`` that no other process holds.

    :param first: the lowest id
    :param last: the highest id (ROS allows 0 .. 232)
    :raises NodeError: if every id of the range is held
    """
    global _next
    span = last - first + 1
    try:
        LOCK_DIR.mkdir(mode=0o700, exist_ok=True)
    except OSError:  # nowhere to lock: take the next id in turn
        _next += 1
        return DomainClaim(first + (_next - 1) % span, None)
    for k in range(span):
        domain_id = first + (_next + k) % span
        try:
            fd = _try_lock(domain_id)
        except OSError:  # a lock file that cannot be opened: take the id unlocked
            fd = -1
        if fd is not None:
            _next += k + 1
            return DomainClaim(domain_id, None if fd < 0 else fd)
    raise NodeError(f'every ROS domain {first}..{last} is held by another process '
                    f'(lock files in {LOCK_DIR})')


def check_domain_variable(environ=os.environ) -> None:
    """Check ``ROS_DOMAIN_ID`` before rclpy starts: unset, empty, or a whole number 0 .. 232.

    Outside that range Fast DDS cannot create the node's participant: it prints its own
    lines and the node fails without saying why.

    :raises InputError: for any other value, in one line
    """
    value = environ.get('ROS_DOMAIN_ID', '').strip()
    if not value:
        return
    try:
        domain_id = int(value)
    except ValueError:
        domain_id = None
    if domain_id is None or not 0 <= domain_id <= MAX_DOMAIN_ID:
        raise InputError(f'ROS_DOMAIN_ID={value!r}: must be a whole number from 0 to '
                         f'{MAX_DOMAIN_ID} (Fast DDS has no ports for a higher domain)')
