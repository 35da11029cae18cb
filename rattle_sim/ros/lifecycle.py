"""A node's life in a process: start-up, spin until a stop request, shutdown, exit code.

:func:`run` initialises rclpy *without* its signal handlers (a
:class:`~rattle_sim.ros.shutdown.StopRequest` handles the signals), builds the
node, spins it until a stop is requested (a signal, or the node itself), then
lets the node finish (``node.finish()``, which returns its exit code) and only
then shuts rclpy down, from the main thread.  So no signal and no other thread
can invalidate the context while the node still works (the ``context is not
valid`` race of ``rclpy.spin`` on SIGTERM).

:func:`join_domain_early` lets a script join the ROS domain before it imports the
node's modules, so that DDS discovery runs while they load.

A bad start-up value is one line on stderr and exit code 2: rclpy's argument
errors (a malformed params file), rclpy's parameter errors (a wrong type for a
parameter rclpy declares itself, such as ``use_sim_time``) and rattle_sim's
input errors; so is a ``ROS_DOMAIN_ID`` that Fast DDS cannot take.
"""

import re
import sys
from typing import Callable

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
import rclpy.logging
from rclpy.signals import SignalHandlerOptions

from rattle_sim.errors import EXIT_OK, EXIT_USAGE, InputError, RattleSimError, RecordingError
from rattle_sim.ros.domains import check_domain_variable
from rattle_sim.ros.shutdown import StopRequest

__all__ = ['EARLY_NODE', 'join_domain_early', 'run', 'spin_until_stopped']

#: Longest wait of the executor before the stop request is looked at again [s]; a stop
#: request or signal ends the wait at once (a guard condition), so this is a safety net.
SPIN_PERIOD_S = 1.0

#: The hidden node (a leading underscore hides it from ``ros2 node list``) that joins the
#: domain before the node exists (:func:`join_domain_early`).
EARLY_NODE = '_rattle_sim_joining'

_early = {}  # the hidden node of join_domain_early, until the node exists


def _init_rclpy(args) -> None:
    """Check ``ROS_DOMAIN_ID``, then initialise rclpy without its signal handlers.

    :raises InputError: for a domain Fast DDS cannot take
    :raises RuntimeError: rclpy's error (rcl's own log of it is kept quiet)
    """
    quiet = rclpy.logging.LoggingSeverity
    rclpy.logging.set_logger_level('rcl', quiet.FATAL)  # rcl would log the error once more
    try:
        check_domain_variable()
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    finally:
        rclpy.logging.set_logger_level('rcl', quiet.UNSET)


def join_domain_early(args=None) -> bool:
    """Initialise rclpy and join the ROS domain now; return whether it did.

    For a script that then imports the node's modules (numpy, numba, scipy: about a
    second) and loads the engine: DDS discovery runs meanwhile.  A subscriber that waits
    for the node, started just before it (a launch file, a test), discovers a participant
    created this early within its own first announcements; one created a second later
    could wait for its next announcement, 3 s later with Fast DDS's defaults (measured:
    the first message then arrived 3.5 s after the start in 5 of 6 starts).  rmw creates
    the participant with the context's first node, so this creates a hidden node with no
    endpoints, which :func:`run` destroys once the node exists.  Where rclpy cannot start
    (a malformed argument, a domain Fast DDS cannot take) it does nothing: :func:`run`
    then says why.

    :param args: command-line arguments for rclpy (None: ``sys.argv``)
    """
    from rclpy.parameter import Parameter

    try:
        _init_rclpy(args)
    except (InputError, RuntimeError):
        return False
    _early['node'] = rclpy.create_node(
        EARLY_NODE, use_global_arguments=False, enable_rosout=False,
        start_parameter_services=False,
        parameter_overrides=[Parameter('start_type_description_service', value=False)])
    return True


def _leave_early() -> None:
    node = _early.pop('node', None)
    if node is not None:
        node.destroy_node()


def spin_until_stopped(node, stop: StopRequest) -> None:
    """Serve the node's callbacks until ``stop`` is set (or the context is shut down).

    Each turn of the executor costs about 0.7 ms of CPU in rclpy (its wait set is built
    in Python), so it waits for work, not on a poll: the stop request wakes it.
    """
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    wake = node.create_guard_condition(lambda: None)
    stop.add_waker(wake.trigger)
    try:
        while not stop.is_set():
            executor.spin_once(timeout_sec=SPIN_PERIOD_S)
    except ExternalShutdownException:
        pass
    finally:
        stop.remove_waker(wake.trigger)
        node.destroy_guard_condition(wake)
        executor.remove_node(node)


def _one_line(name: str, exc: BaseException) -> str:
    text = re.sub(r',? at /\S+:\d+', '', str(exc))  # rcl's C source locations
    text = ' '.join(text.replace('failed to initialize rcl: ', '').split())
    return f'{name}: error: {text or type(exc).__name__}'


def run(factory: Callable, name: str, *, args=None, stop: StopRequest = None) -> int:
    """Run a node from start-up to shutdown; return the process's exit code.

    :param factory: builds the node: ``factory(stop=stop)``; the node has
        ``finish() -> int`` (its exit code) and ``destroy_node()``
    :param name: the program name for error lines
    :param args: command-line arguments for rclpy (None: ``sys.argv``)
    :param stop: the stop request (None: a new one, its signal handlers installed here)
    """
    stop = stop if stop is not None else StopRequest().install()
    try:
        if 'node' not in _early:  # joined already (join_domain_early)
            _init_rclpy(args)
    except (InputError, RuntimeError) as exc:  # RCLError: a malformed params file or argument
        print(_one_line(name, exc).replace('error: ', 'error: cannot start: ', 1),
              file=sys.stderr)
        return EXIT_USAGE
    node, code = None, EXIT_OK
    try:
        try:
            node = factory(stop=stop)
        finally:
            _leave_early()
        spin_until_stopped(node, stop)
    except (InputError, RecordingError, ParameterException) as exc:  # bad start-up values
        print(_one_line(name, exc), file=sys.stderr)
        code = EXIT_USAGE
    except RattleSimError as exc:
        print(_one_line(name, exc), file=sys.stderr)
        code = exc.exit_code
    finally:
        if node is not None:
            code = max(code, node.finish())
            node.destroy_node()
        rclpy.try_shutdown()
    return code
