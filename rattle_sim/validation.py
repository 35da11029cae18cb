"""Validation at the boundary: files and values in, one-line errors out.

Every file a user hands rattle_sim (a preset, a params file, a study or a
targets file) and every command-line value passes through a pydantic schema
here.  A failure becomes one :class:`~rattle_sim.errors.ParameterError` that
names the field path and the value as the user wrote it, or a
:class:`~rattle_sim.errors.ConfigError` for a file that cannot be read.
"""

from pathlib import Path
from typing import Any, Sequence, Type, TypeVar, Union

import pydantic
import yaml

from rattle_sim.errors import ConfigError, ParameterError

__all__ = ['field_path', 'read_yaml', 'validate']

Schema = TypeVar('Schema', bound=pydantic.BaseModel)


def field_path(location: Sequence[Union[str, int]]) -> str:
    """Return a pydantic error location as a dotted path with indices, e.g. ``a.b[2]``."""
    path = ''
    for part in location:
        if isinstance(part, int):
            path += f'[{part}]'
        elif path:
            path += f'.{part}'
        else:
            path = str(part)
    return path


def validate(schema: Type[Schema], data: Any, *, source: Union[str, None] = None,
             prefix: str = '') -> Schema:
    """Return ``data`` validated by ``schema``; raise one ParameterError on the first failure.

    :param schema: the pydantic model class
    :param data: the raw data (parsed YAML, a dict of command-line values, ...)
    :param source: where the data came from (a file path), prefixed to the field path
    :param prefix: a path prefix inside the source, e.g. ``cells[3]``
    :raises ParameterError: naming ``source: prefix.path``, the value and the reason
    """
    try:
        return schema.model_validate(data)
    except pydantic.ValidationError as exc:
        error = exc.errors(include_url=False)[0]
        path = field_path([p for p in (prefix,) if p] + list(error['loc']))
        reason = error['msg']
        if reason.startswith('Value error, '):
            reason = reason[len('Value error, '):]
        if source:
            path = f'{source}: {path}' if path else str(source)
        raise ParameterError(path, error.get('input'), reason) from None


def read_yaml(source: Union[str, Path], text: Union[str, None] = None) -> Any:
    """Parse a YAML file (or ``text``), turning every failure into a one-line ConfigError.

    :param source: file path (read unless ``text`` is given); used in messages
    :param text: the YAML text, if already read
    :return: the parsed document; an empty document gives ``{}``
    """
    try:
        if text is None:
            text = Path(source).read_text(encoding='utf-8')
        data = yaml.safe_load(text)
    except UnicodeDecodeError as exc:
        raise ConfigError(f'{source}: not a UTF-8 text file (byte {exc.start}: '
                          f'{exc.object[exc.start:exc.start + 1]!r})') from None
    except IsADirectoryError:
        raise ConfigError(f'{source}: is a directory, not a YAML file') from None
    except OSError as exc:
        raise ConfigError(f'{source}: cannot read: {exc.strerror or exc}') from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' line {mark.line + 1}, column {mark.column + 1}' if mark else ''
        problem = getattr(exc, 'problem', None) or str(exc).splitlines()[0]
        raise ConfigError(f'{source}:{where}: malformed YAML: {problem}') from None
    except (ValueError, RecursionError) as exc:  # e.g. a NUL byte, absurd nesting
        raise ConfigError(f'{source}: malformed YAML: {str(exc).splitlines()[0]}') from None
    return {} if data is None else data
