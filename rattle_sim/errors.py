"""Errors raised by rattle_sim, and the exit code of each, in one place.

Every error the package raises derives from :class:`RattleSimError`.  Bad input
(a preset, params, study or targets file, a command-line value, a topic
message, a bag that cannot be read) is an :class:`InputError`: the tools print
its one-line message and exit with :data:`EXIT_USAGE`.  A run that fails for
another reason is a :class:`SimulationError`, a :class:`RecordingError` or an
:class:`OutputError` (:data:`EXIT_FAILURE`).
"""

__all__ = [
    'EXIT_FAILURE', 'EXIT_INTERRUPTED', 'EXIT_OK', 'EXIT_RATTLE', 'EXIT_TRUNCATED',
    'EXIT_USAGE', 'BagError', 'ConfigError', 'ControlError', 'DocsError', 'InputError',
    'NodeError', 'OutputError', 'ParameterError',
    'RattleSimError', 'RecordingError', 'SimulationError', 'UnknownPresetError', 'exit_code',
]

#: Success.
EXIT_OK = 0
#: A run failed (integration, recording, a worker).
EXIT_FAILURE = 1
#: Bad input: one line on stderr names the field and the value.
EXIT_USAGE = 2
#: ``design-check``: the clutch rattles somewhere in the operating range.
EXIT_RATTLE = 3
#: ``rattle-analyze`` / ``rattle-replay``: the recording is incomplete (the bag is truncated or
#: not finalised, or its session ended in the node's death or a recording failure); the tool
#: read it up to its end.
EXIT_TRUNCATED = 4
#: Interrupted by SIGINT (128 + 2, as a shell reports it).
EXIT_INTERRUPTED = 130


class RattleSimError(Exception):
    """Base class of every error raised by rattle_sim."""

    #: Exit code of a command-line tool that stops on this error.
    exit_code = EXIT_FAILURE


class InputError(RattleSimError, ValueError):
    """Bad input: a file, a value or a message that rattle_sim refuses."""

    exit_code = EXIT_USAGE


class ParameterError(InputError):
    """A parameter failed validation.

    :param field: dotted path of the offending field, e.g. ``clutch.stiffness_kgfm_per_deg[2]``
    :param value: the rejected value, as written by the user
    :param reason: why it was rejected
    """

    def __init__(self, field: str, value: object, reason: str) -> None:
        self.field = field
        self.value = value
        self.reason = reason
        super().__init__(f'{field} = {_short(value)}: {reason}')

    def within(self, prefix: str) -> 'ParameterError':
        """Return the same error with its field path prefixed by ``prefix.``."""
        return ParameterError(f'{prefix}.{self.field}' if self.field else prefix, self.value,
                              self.reason)


class ConfigError(InputError):
    """A configuration file could not be read or parsed."""


class UnknownPresetError(ConfigError, KeyError):
    """The requested preset does not exist."""

    def __str__(self) -> str:
        """Return the message without KeyError's quoting."""
        return str(self.args[0]) if self.args else ''


class BagError(InputError):
    """A bag could not be found or read."""


class SimulationError(RattleSimError):
    """A simulation failed: step underflow, a step budget, non-finite values, a bad mode."""


class ControlError(RattleSimError):
    """A request to pause, resume, step or reset the simulation that cannot be served."""


class NodeError(RattleSimError):
    """The ROS node failed, did not answer, or a message of its could not be built."""


class RecordingError(RattleSimError):
    """A recording could not be started or written."""


class OutputError(RattleSimError):
    """An output file (a figure) could not be written: a missing or read-only folder, full disk."""


class DocsError(RattleSimError):
    """A docs page could not be generated: a block's command failed, a check is undescribed."""


def _short(value: object, limit: int = 80) -> str:
    """Return ``repr(value)`` cut to ``limit`` characters, so that a message stays one line."""
    text = repr(value).replace('\n', ' ')
    return text if len(text) <= limit else text[:limit - 3] + '...'


def exit_code(exc: BaseException) -> int:
    """Return the exit code of a tool that stops on ``exc``."""
    if isinstance(exc, KeyboardInterrupt):
        return EXIT_INTERRUPTED
    return getattr(exc, 'exit_code', EXIT_FAILURE)
