"""Errors raised by rattle_sim."""


class RattleSimError(Exception):
    """Base class of every error raised by rattle_sim."""


class ParameterError(RattleSimError, ValueError):
    """A parameter failed validation.

    :param field: dotted name of the offending field, e.g. ``clutch.stiffness[2]``
    :param value: the rejected value
    :param reason: why it was rejected
    """

    def __init__(self, field: str, value: object, reason: str) -> None:
        self.field = field
        self.value = value
        self.reason = reason
        super().__init__(f'{field} = {value!r}: {reason}')

    def within(self, prefix: str) -> 'ParameterError':
        """Return the same error with its field name prefixed by ``prefix.``."""
        return ParameterError(f'{prefix}.{self.field}', self.value, self.reason)


class ConfigError(RattleSimError, ValueError):
    """A configuration file could not be read or parsed."""


class UnknownPresetError(ConfigError, KeyError):
    """The requested preset does not exist."""

    def __str__(self) -> str:
        """Return the message without KeyError's quoting."""
        return str(self.args[0]) if self.args else ''
