"""Control of a running simulation: pause, resume, step and reset, asked from another thread.

The integration loop (:class:`rattle_sim.live.runner.LiveRunner`) owns the
simulation; a request to pause, resume, step or reset is handed to it through a
:class:`Control`, which the loop looks at at every chunk boundary (and waits on
while paused).  The asking thread (the node's executor, serving a service call)
waits until the loop has served the request and gets its outcome: the simulated
time afterwards, or why it was refused.  One request at a time; a request made
while the loop is ending is refused.
"""

from dataclasses import dataclass, field
import threading
from typing import Optional, Union

from rattle_sim.errors import ControlError

__all__ = ['Control', 'PAUSE', 'Request', 'RESET', 'RESUME', 'STEP']

#: The kinds of request.
PAUSE, RESUME, STEP, RESET = 'pause', 'resume', 'step', 'reset'


@dataclass
class Request:
    """One request and, once served, its outcome.

    :param kind: :data:`PAUSE`, :data:`RESUME`, :data:`STEP` or :data:`RESET`
    :param periods: publish periods to step (:data:`STEP` only)
    """

    kind: str
    periods: int = 0
    done: threading.Event = field(default_factory=threading.Event)
    #: The simulated time after the request was served [s].
    t: Optional[float] = None
    #: Why it was refused, or None.
    refused: Optional[str] = None


class Control:
    """The mailbox between the threads that ask and the loop that serves (thread-safe)."""

    def __init__(self) -> None:
        self._condition = threading.Condition()
        self._pending: Optional[Request] = None
        self._closed: Optional[str] = None

    def ask(self, kind: str, periods: int = 0, *, timeout: float = 30.0) -> float:
        """Hand a request to the loop and wait until it is served; return the time then [s].

        :raises ControlError: if the loop refused it (a step while running), is ending,
            or did not serve it within ``timeout`` seconds
        """
        request = Request(kind, int(periods))
        with self._condition:
            if not self._condition.wait_for(lambda: self._pending is None or self._closed,
                                            timeout):
                raise ControlError(f'{kind}: another request is still being served')
            if self._closed:
                raise ControlError(f'{kind}: refused, {self._closed}')
            self._pending = request
            self._condition.notify_all()
        if not request.done.wait(timeout):
            raise ControlError(f'{kind}: not served within {timeout:g} s')
        if request.refused:
            raise ControlError(f'{kind}: {request.refused}')
        return request.t

    def take(self, wait_s: float = 0.0) -> Optional[Request]:
        """Return the pending request (the loop's side), waiting up to ``wait_s`` for one."""
        with self._condition:
            if self._pending is None and wait_s > 0.0:
                self._condition.wait(wait_s)
            return self._pending

    def serve(self, request: Request, *, t: Optional[float] = None,
              refused: Union[str, None] = None) -> None:
        """Settle ``request`` (the loop's side): the time afterwards, or why it was refused."""
        request.t, request.refused = t, refused
        with self._condition:
            if self._pending is request:
                self._pending = None
            self._condition.notify_all()
        request.done.set()

    def close(self, reason: str) -> None:
        """Refuse the pending request and every later one, for ``reason`` (the loop ends)."""
        with self._condition:
            self._closed = reason
            pending, self._pending = self._pending, None
            self._condition.notify_all()
        if pending is not None:
            pending.refused = reason
            pending.done.set()

    def wake(self) -> None:
        """Wake a loop waiting in :meth:`take` (a stop request, say)."""
        with self._condition:
            self._condition.notify_all()
