"""Stop requests: SIGINT, SIGTERM and SIGHUP ask the node to shut down cleanly (ROS-free).

A terminal's Ctrl-C sends SIGINT to the whole process group, ``ros2 launch``
forwards one more SIGINT and then escalates to SIGTERM, and closing a terminal
sends SIGHUP.  The node must finish its bag whatever arrives, whenever it
arrives.  So a :class:`StopRequest` turns the first of these signals into a
request to stop, and counts every later one (the node logs them and goes on
shutting down); a handler never raises, so no ``KeyboardInterrupt`` can cut
the shutdown short.  ``SIGKILL`` (or ``SIGQUIT``, Ctrl+Backslash) still ends the
process at once; the bag writer then finalises the bag when its input ends.

A process that starts the node may die without stopping it (``ros2 launch``
killed with SIGTERM exits at once and leaves its children running).
:meth:`StopRequest.watch_parent` turns the death of the process that started
this one into a stop request: the process is then adopted by another (init,
or a subreaper), so its parent id changes, which a daemon thread checks every
:data:`PARENT_POLL_S`.  (Linux's ``PR_SET_PDEATHSIG`` is not used: it fires
when the parent *thread* that started the process ends, which a parent that
starts its children from a worker thread does while it lives on.)

The ``sim_node`` script installs a :class:`StopRequest`'s handlers *before* the
node's imports (numpy, numba, rclpy: about a second), so that a signal during
start-up is a stop request too (from about 0.1 s after the process starts, once
the interpreter runs this module).  rclpy's own signal handlers are not
installed (the node initialises rclpy without them).

A thread blocked in C (the executor waiting for work) would see a signal only when its
wait ends, since Python runs signal handlers between bytecodes of the main thread.  So
:meth:`StopRequest.install` also has the signals written to a socket
(:func:`signal.set_wakeup_fd`) that a daemon thread reads, and :meth:`StopRequest.add_waker`
names what that thread, and every request, calls to end such a wait at once (the node's
executor: a guard condition's ``trigger``).  The executor then waits without a timeout to
poll at.
"""

import os
import signal
import socket
import threading  # and nothing heavier: this module is imported before the handlers exist

__all__ = ['PARENT_POLL_S', 'STOP_SIGNALS', 'StopRequest']

#: The signals that ask the node to stop.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

#: How often :meth:`StopRequest.watch_parent` looks at the parent process [s].
PARENT_POLL_S = 0.25


class StopRequest:
    """A request to stop, set by a signal or by the program; it waits like an Event.

    :param signals: the signals that set it, once :meth:`install` ed
    """

    def __init__(self, signals: tuple = STOP_SIGNALS) -> None:
        self._event = threading.Event()
        self._signals = tuple(signals)
        self._previous = {}
        self._reported = 0
        #: Every stop signal received, in order (signal numbers).
        self.received = []
        #: The signals received once a stop had been requested (signal numbers).
        self.late = []
        #: Why the stop was requested first (a signal's name or the program's reason), or None.
        self.reason = None
        #: The process that started this one (its parent when this request was made).
        self.parent_pid = os.getppid()
        self._watcher = None
        self._wakers = []
        self._wakeup = None  # the socket pair that the signals are written to, once installed

    def install(self) -> 'StopRequest':
        """Handle the stop signals from now on (main thread only); return self."""
        for signum in self._signals:
            self._previous[signum] = signal.signal(signum, self._on_signal)
        if self._wakeup is None:
            self._wakeup = socket.socketpair()
            for end in self._wakeup:
                end.setblocking(False)
            self._wakeup[0].setblocking(True)
            signal.set_wakeup_fd(self._wakeup[1].fileno(), warn_on_full_buffer=False)
            threading.Thread(target=self._wake_on_signals, args=(self._wakeup[0],),
                             name='rattle_sim_signal_wake', daemon=True).start()
        return self

    def add_waker(self, waker) -> None:
        """Call ``waker()`` on every stop request and stop signal, from then on (any thread).

        :param waker: ends a wait that should notice the stop at once (it must not raise)
        """
        self._wakers.append(waker)

    def remove_waker(self, waker) -> None:
        """Stop calling ``waker`` (given to :meth:`add_waker`)."""
        if waker in self._wakers:
            self._wakers.remove(waker)

    def _wake(self) -> None:
        for waker in list(self._wakers):
            waker()

    def _wake_on_signals(self, reader: socket.socket) -> None:
        while True:
            try:
                if not reader.recv(64):
                    return
            except OSError:
                return
            self._wake()

    def restore(self) -> None:
        """Put back the handlers that were installed before :meth:`install`."""
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        self._previous.clear()
        self._close_wakeup()

    def _close_wakeup(self) -> None:
        if self._wakeup is not None:
            signal.set_wakeup_fd(-1)
            reader, writer = self._wakeup
            writer.close()  # the reading thread sees the end of its input and returns
            reader.close()
            self._wakeup = None

    def ignore(self) -> None:
        """Ignore the stop signals from now on, for a process that is ending.

        A signal after the node has finished (``ros2 launch``'s forwarded SIGINT may come
        that late) would otherwise meet the restored default handler and end the process
        by SIGINT (exit -2) during the interpreter's teardown.
        """
        for signum in self._signals:
            signal.signal(signum, signal.SIG_IGN)
        self._previous.clear()

    def watch_parent(self, poll_s: float = PARENT_POLL_S) -> None:
        """Request a stop once the process that started this one has ended (on a thread).

        Its end is seen at once if it came before this call.  A process started by init
        (parent id 1) has no parent to watch.

        :param poll_s: how often the parent id is looked at [s]
        """
        if self._watcher is not None or self.parent_pid <= 1:
            return

        def watch(parent: int = self.parent_pid) -> None:
            while os.getppid() == parent:
                if self._event.wait(poll_s):
                    return
            self.request(f'the parent process {parent} ended')

        self._watcher = threading.Thread(target=watch, name='rattle_sim_parent_watch',
                                         daemon=True)
        self._watcher.start()

    def _on_signal(self, signum: int, frame) -> None:
        # Runs in the main thread between two bytecodes: record only, never print or raise.
        self.received.append(signum)
        if self.is_set():
            self.late.append(signum)
        self.request(signal.Signals(signum).name)

    def request(self, reason: str) -> None:
        """Ask to stop, for ``reason`` (kept if it is the first request)."""
        if self.reason is None:
            self.reason = reason
        self._event.set()
        self._wake()

    def is_set(self) -> bool:
        """Return True once a stop was requested."""
        return self._event.is_set()

    def wait(self, timeout: float = None) -> bool:
        """Wait up to ``timeout`` seconds for a stop request; return True if there is one."""
        return self._event.wait(timeout)

    def unreported(self) -> list:
        """Return the names of the :attr:`late` signals received since the last call."""
        new = self.late[self._reported:]
        self._reported += len(new)
        return [signal.Signals(s).name for s in new]
